//! The shipped calibration files load, imports agree with their wrapped forms, OCamCalib's
//! own inverse polynomial agrees with the refined projection, and bad files give errors
//! that name the file and the field.

use f2m_runtime::lens::{file, CalibError, Lens};
use glam::{DVec2, DVec3};

fn calib(name: &str) -> std::path::PathBuf {
    f2m_tests::workspace_root().join("calib").join(name)
}

#[test]
fn default_is_a_190_degree_equidistant_headset_lens() {
    let c = file::load(calib("default.toml")).unwrap();
    assert_eq!((c.width_px, c.height_px), (256, 256));
    let Lens::Equidistant(l) = &c.lens else {
        panic!("expected equidistant")
    };
    assert!((c.lens.max_theta_rad().to_degrees() - 95.0).abs() < 1e-9);
    // The image circle fits the sensor.
    let r = l.f_px * c.lens.max_theta_rad();
    assert!(
        l.cx_px - r >= 0.0 && l.cx_px + r <= 256.0 && l.cy_px - r >= 0.0 && l.cy_px + r <= 256.0
    );
    // Mount: the optical axis points down the head (-y), image up is forward (+z), and
    // the camera sits in front of and above the head joint.
    let m = c.cam_from_head;
    assert!((m.rotation * DVec3::NEG_Y - DVec3::Z).length() < 1e-12);
    assert!((m.rotation * DVec3::Z - DVec3::NEG_Y).length() < 1e-12);
    let cam_in_head = m.rotation.transpose() * -m.translation_m;
    assert!(cam_in_head.z > 0.05 && cam_in_head.y > 0.0, "{cam_in_head}");
}

#[test]
fn wrapped_imports_equal_direct_imports() {
    let direct = file::load(calib("opencv_fisheye_example.yaml")).unwrap();
    let wrapped = file::load(calib("headset_opencv.toml")).unwrap();
    assert_eq!(
        (direct.width_px, direct.height_px),
        (wrapped.width_px, wrapped.height_px)
    );
    let (Lens::KannalaBrandt(a), Lens::KannalaBrandt(b)) = (&direct.lens, &wrapped.lens) else {
        panic!()
    };
    assert_eq!((a.fx_px, a.cx_px, a.k), (b.fx_px, b.cx_px, b.k));
    assert!((wrapped.lens.max_theta_rad().to_degrees() - 95.0).abs() < 1e-9);
    assert_ne!(
        direct.fingerprint(),
        wrapped.fingerprint(),
        "mount and range differ"
    );

    let direct = file::load(calib("ocam_example_calib_results.txt")).unwrap();
    let wrapped = file::load(calib("headset_ocam.toml")).unwrap();
    assert_eq!(direct.lens, wrapped.lens);
    assert_eq!((direct.width_px, direct.height_px), (1280, 1024));
}

#[test]
fn ocam_invpol_agrees_with_refined_projection() {
    let c = file::load(calib("ocam_example_calib_results.txt")).unwrap();
    let Lens::Ocam(o) = &c.lens else {
        panic!("expected ocam")
    };
    let max = c.lens.max_theta_rad();
    assert!(max.to_degrees() > 140.0, "{}", max.to_degrees());
    let mut worst: f64 = 0.0;
    for i in 0..=100 {
        let theta = max * f64::from(i) / 100.0;
        for j in 0..16 {
            let az = std::f64::consts::TAU * f64::from(j) / 16.0;
            let ray = DVec3::new(theta.sin() * az.cos(), theta.sin() * az.sin(), theta.cos());
            let a = c.lens.project_f64(ray).unwrap();
            let b = o.project_invpol(ray).unwrap();
            worst = worst.max((a - b).length());
        }
    }
    // The example's invpol was fitted to 0.02 px, like OCamCalib's findinvpoly.
    assert!(worst < 0.05, "invpol vs ss: {worst} px");
    // The centre pixel looks along the axis.
    let axis = c
        .lens
        .unproject_f64(DVec2::new(o.yc_col_px + 0.5, o.xc_row_px + 0.5))
        .unwrap();
    assert!((axis - DVec3::Z).length() < 1e-12);
}

fn write(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("f2m-lens-calib-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn errors_name_file_field_and_expectation() {
    let base = std::fs::read_to_string(calib("default.toml")).unwrap();
    let cases: [(&str, String, &[&str]); 5] = [
        (
            "missing.toml",
            base.replace("f_px = 76.0", ""),
            &["missing.toml", "lens.f_px", "pixels per radian"],
        ),
        (
            "nonfinite.toml",
            base.replace("cx_px = 128.0", "cx_px = nan"),
            &["lens.cx_px", "finite"],
        ),
        (
            "fov.toml",
            base.replace("fov_deg = 190.0", "fov_deg = 361.0"),
            &["lens.fov_deg", "360"],
        ),
        (
            "model.toml",
            base.replace("\"equidistant\"", "\"pinhole\""),
            &["lens.model", "kannala_brandt"],
        ),
        (
            "mount.toml",
            base.replace(
                "translation_m = [0.0, 0.10, 0.02]",
                "translation_m = [0.0, 0.10]",
            ),
            &["mount.translation_m", "3 numbers"],
        ),
    ];
    for (name, text, needles) in cases {
        let e = file::load(write(name, &text)).unwrap_err().to_string();
        for n in needles {
            assert!(e.contains(n), "{name}: `{e}` lacks `{n}`");
        }
    }
    // Non-monotonic Kannala-Brandt polynomial over the requested FOV.
    let kb = std::fs::read_to_string(calib("kannala_brandt_example.toml")).unwrap();
    let e = file::load(write("kb.toml", &kb.replace("k = [0.0187", "k = [-0.35"))).unwrap_err();
    assert!(matches!(e, CalibError::Lens { .. }), "{e}");
    let e = e.to_string();
    assert!(
        e.contains("kb.toml") && e.contains("lens.k") && e.contains("stops increasing"),
        "{e}"
    );
    // OpenCV YAML with a pinhole (5-coefficient) distortion vector.
    let y = std::fs::read_to_string(calib("opencv_fisheye_example.yaml")).unwrap();
    let y = y
        .replace("rows: 4", "rows: 5")
        .replace("0.00069802257941196141 ]", "0.00069802257941196141, 0. ]");
    let e = file::load(write("pinhole.yaml", &y))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pinhole.yaml") && e.contains("distortion_coefficients") && e.contains("4x1"),
        "{e}"
    );
    // OCamCalib file asking for more than its ss covers, through a TOML import.
    let t = std::fs::read_to_string(calib("headset_ocam.toml")).unwrap();
    let dir = calib("");
    let t = t.replace(
        "import = \"",
        &format!("fov_deg = 320.0\nimport = \"{}/", dir.display()),
    );
    let e = file::load(write("ocam.toml", &t)).unwrap_err().to_string();
    assert!(
        e.contains("ocam_example_calib_results.txt")
            && e.contains("fov_deg")
            && e.contains("valid range"),
        "{e}"
    );
}
