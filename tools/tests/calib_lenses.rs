//! The calibrations for generalisation checks (`docs/synth.md`, "Lenses for
//! generalisation checks"): each loads through the lens module with the documented size,
//! field of view and model, and `f2m equirect` runs on an image of its sensor size; the
//! held-out lens is the equisolid projection it claims to be.

use std::process::Command;

use f2m_runtime::lens::{Calibration, Lens};
use glam::Vec3;

mod common;
use common::{root};

/// (file, training lens?, model name, width, height, full FOV degrees)
const LENSES: [(&str, bool, &str, u32, u32, f64); 4] = [
    ("calib/train_equidistant_200.toml", true, "equidistant", 288, 288, 200.0),
    ("calib/train_kb_185.toml", true, "kannala_brandt", 320, 240, 185.0),
    ("calib/train_kb_205.toml", true, "kannala_brandt", 256, 256, 205.0),
    ("calib/heldout_lens.toml", false, "kannala_brandt", 360, 360, 220.0),
];

#[test]
fn lens_files_load_with_their_documented_geometry() {
    let mut train_fovs = Vec::new();
    let mut held_fov = 0.0;
    for (file, train, model, w, h, fov) in LENSES {
        let c = Calibration::load(root().join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(c.lens.model_name(), model, "{file}");
        assert_eq!((c.width_px, c.height_px), (w, h), "{file}");
        let got = 2.0 * c.lens.max_theta_rad().to_degrees();
        assert!((got - fov).abs() < 1e-9, "{file}: fov {got}");
        // The optical axis lands near the sensor centre and the edge of the field of
        // view is still inside the sensor horizontally.
        let centre = c.lens.project(Vec3::Z).unwrap();
        assert!((centre.x - w as f32 / 2.0).abs() < 2.0 && (centre.y - h as f32 / 2.0).abs() < 2.0, "{file}: centre {centre}");
        let t = (c.lens.max_theta_rad() - 1e-6) as f32;
        let edge = c.lens.project(Vec3::new(t.sin(), 0.0, t.cos())).unwrap();
        assert!(edge.x > w as f32 * 0.9 && edge.x < w as f32, "{file}: edge of the FOV at x = {}", edge.x);
        // Round trip through unprojection at the edge of the range.
        let back = c.lens.unproject(edge).unwrap().normalize();
        assert!((back - Vec3::new(t.sin(), 0.0, t.cos())).length() < 1e-4, "{file}");
        if train {
            assert!((180.0..=210.0).contains(&fov), "{file}");
            train_fovs.push(fov);
        } else {
            held_fov = fov;
        }
    }
    assert!(train_fovs.iter().all(|f| *f != held_fov), "the held-out FOV is not a training FOV");
}

#[test]
fn heldout_lens_is_equisolid() {
    let c = Calibration::load(root().join("calib/heldout_lens.toml")).unwrap();
    let Lens::KannalaBrandt(l) = &c.lens else { panic!("expected kannala_brandt") };
    for i in 1..=110 {
        // Up to the edge of the field of view (110 degrees), in f64.
        let th = (f64::from(i) - 1e-9).to_radians();
        let p = c.lens.project_f64(glam::DVec3::new(th.sin(), 0.0, th.cos())).unwrap();
        let r_px = p.x - l.cx_px;
        let equisolid_px = 2.0 * l.fx_px * (th / 2.0).sin();
        assert!((r_px - equisolid_px).abs() < 1e-4, "theta {i} deg: {r_px} vs {equisolid_px}");
    }
    // Every training lens is far from equisolid at the edge of its view (or 100 degrees):
    // more than 10 px off.
    for (file, train, ..) in LENSES {
        if !train {
            continue;
        }
        let c = Calibration::load(root().join(file)).unwrap();
        let (fx, cx) = match &c.lens {
            Lens::Equidistant(l) => (l.f_px, l.cx_px),
            Lens::KannalaBrandt(l) => (l.fx_px, l.cx_px),
            _ => unreachable!(),
        };
        let th = (c.lens.max_theta_rad() - 1e-9).min(100f64.to_radians());
        let p = c.lens.project_f64(glam::DVec3::new(th.sin(), 0.0, th.cos())).unwrap();
        let equisolid_px = 2.0 * fx * (th / 2.0).sin();
        assert!((p.x - cx - equisolid_px).abs() > 10.0, "{file} is close to equisolid");
    }
}

#[test]
fn equirect_runs_on_every_lens() {
    let dir = std::env::temp_dir().join(format!("f2m_calib_lenses_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (file, _, _, w, h, _) in LENSES {
        let input = dir.join(format!("{w}x{h}.png"));
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, 128]));
        img.save(&input).unwrap();
        let out = dir.join("eq.png");
        let o = Command::new(env!("CARGO_BIN_EXE_f2m"))
            .current_dir(root())
            .args(["equirect", "--calib", file])
            .arg(&input)
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "f2m equirect --calib {file}: {}", String::from_utf8_lossy(&o.stderr));
        let eq = image::open(&out).unwrap().to_rgb8();
        // The centre of the equirect view samples the fisheye's centre.
        let c = eq.get_pixel(eq.width() / 2, eq.height() / 2);
        assert!((i32::from(c[0]) - (w / 2 % 256) as i32).abs() <= 3, "{file}: centre {c:?}");
    }
}
