//! Kannala-Brandt lens vs OpenCV's cv::fisheye (golden vectors from
//! `tests/peers/opencv/make_golden.py`), the YAML importer vs cv::FileStorage's output, and
//! the round trip of every lens model across its field of view.

use f2m_runtime::lens::{file, Calibration, KannalaBrandt, Lens};
use glam::{DVec2, DVec3, Vec2, Vec3};
use serde_json::Value;

fn golden() -> Value {
    let path = f2m_tests::golden("opencv_fisheye_golden.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(nums).collect()
}

fn lens_of(case: &Value) -> Lens {
    let k = nums(&case["K"]);
    let d = nums(&case["D"]);
    Lens::KannalaBrandt(
        KannalaBrandt::from_opencv(k[0], k[4], k[2], k[5], [d[0], d[1], d[2], d[3]], 180.0)
            .unwrap(),
    )
}

fn angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

#[test]
fn project_matches_cv_fisheye_project_points() {
    let g = golden();
    let mut worst: f64 = 0.0;
    let mut n = 0;
    for case in g["cases"].as_array().unwrap() {
        let lens = lens_of(case);
        for (ray, px) in rows(&case["rays"]).iter().zip(rows(&case["pixels"])) {
            let ours = lens
                .project_f64(DVec3::new(ray[0], ray[1], ray[2]))
                .unwrap();
            // OpenCV's pixel origin is the centre of the top-left pixel.
            let err = (ours - DVec2::new(px[0] + 0.5, px[1] + 0.5)).length();
            worst = worst.max(err);
            n += 1;
        }
    }
    assert!(n >= 1000, "{n} rays");
    println!("{n} rays: worst |ours - cv2.fisheye.projectPoints| = {worst:.3e} px");
    assert!(worst <= 1e-3, "worst projection difference {worst} px");
}

#[test]
fn unproject_matches_cv_fisheye_undistort_points() {
    let g = golden();
    let mut worst_rad: f64 = 0.0;
    let mut worst_px: f64 = 0.0;
    for case in g["cases"].as_array().unwrap() {
        let lens = lens_of(case);
        for (px, und) in rows(&case["undistort_pixels"])
            .iter()
            .zip(rows(&case["undistorted"]))
        {
            let p = DVec2::new(px[0] + 0.5, px[1] + 0.5);
            let ours = lens.unproject_f64(p).unwrap();
            let cv = DVec3::new(und[0], und[1], 1.0).normalize();
            worst_rad = worst_rad.max(angle(ours, cv));
            // The same difference in pixels: reproject OpenCV's ray.
            worst_px = worst_px.max((lens.project_f64(cv).unwrap() - p).length());
        }
    }
    println!("worst |ours - cv2.fisheye.undistortPoints| = {worst_rad:.3e} rad, {worst_px:.3e} px");
    assert!(
        worst_rad <= 1e-6,
        "worst undistortion difference {worst_rad} rad"
    );
    assert!(
        worst_px <= 1e-3,
        "worst undistortion difference {worst_px} px"
    );
}

#[test]
fn yaml_from_cv_filestorage_imports_exactly() {
    let g = golden();
    let case = &g["cases"][0];
    let calib = file::load(f2m_tests::golden("opencv_fisheye_calib.yaml")).unwrap();
    assert_eq!(u64::from(calib.width_px), case["width"].as_u64().unwrap());
    assert_eq!(u64::from(calib.height_px), case["height"].as_u64().unwrap());
    let Lens::KannalaBrandt(kb) = &calib.lens else {
        panic!("expected a Kannala-Brandt lens")
    };
    let k = nums(&case["K"]);
    let d = nums(&case["D"]);
    // FileStorage prints 17 significant digits: equal to the JSON's doubles within an ulp or so.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-13 * b.abs().max(1.0);
    for (a, b) in [
        (kb.fx_px, k[0]),
        (kb.fy_px, k[4]),
        (kb.cx_px, k[2] + 0.5),
        (kb.cy_px, k[5] + 0.5),
    ] {
        assert!(close(a, b), "{a} vs {b}");
    }
    for (a, b) in kb.k.iter().zip(&d) {
        assert!(close(*a, *b), "{a} vs {b}");
    }
    // Without fov_deg the valid range reaches the image corners.
    let corner = calib.lens.unproject_f64(DVec2::new(0.0, 0.0)).unwrap();
    assert!(angle(corner, DVec3::Z) > 1.5);
}

/// `unproject(project(ray))` within 1e-6 rad through the f32 interface, for rays from the
/// axis to the edge of the valid range (less 1e-6 rad, so that rounding the ray to f32
/// cannot push it past the edge), for every lens model (one calibration file each).
#[test]
fn round_trip_across_the_fov_for_every_model() {
    let root = f2m_tests::workspace_root().join("calib");
    let files = [
        "default.toml",
        "kannala_brandt_example.toml",
        "headset_opencv.toml",
        "headset_ocam.toml",
    ];
    let mut models = Vec::new();
    for f in files {
        let calib: Calibration = file::load(root.join(f)).unwrap_or_else(|e| panic!("{e}"));
        let lens = &calib.lens;
        let max = lens.max_theta_rad();
        let mut worst: f64 = 0.0;
        for i in 0..=200 {
            let theta = (max - 1e-6) * f64::from(i) / 200.0;
            for j in 0..36 {
                let az = std::f64::consts::TAU * f64::from(j) / 36.0 + 0.01;
                let ray = DVec3::new(theta.sin() * az.cos(), theta.sin() * az.sin(), theta.cos());
                let px: Vec2 = lens
                    .project(ray.as_vec3())
                    .unwrap_or_else(|| panic!("{f}: theta {theta}"));
                let back: Vec3 = lens
                    .unproject(px)
                    .unwrap_or_else(|| panic!("{f}: theta {theta} px {px}"));
                worst = worst.max(angle(ray, back.as_dvec3()));
            }
        }
        println!(
            "{f} ({}): worst f32 round trip {worst:.3e} rad",
            lens.model_name()
        );
        assert!(
            worst <= 1e-6,
            "{f} ({}): worst round trip {worst} rad",
            lens.model_name()
        );
        // Past the range there is no pixel.
        let beyond = DVec3::new((max + 1e-3).sin(), 0.0, (max + 1e-3).cos());
        assert!(lens.project_f64(beyond).is_none(), "{f}");
        models.push(lens.model_name());
    }
    for m in ["equidistant", "kannala_brandt", "ocam"] {
        assert!(models.contains(&m), "{m} not covered");
    }
}
