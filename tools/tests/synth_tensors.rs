//! `f2m synth --train-tensors`: the training tensors written straight from the renderer
//! equal what the runtime's remap makes of the same run's recording, frame by frame, and
//! the labels equal the recording's ground truth (data.py's `build()` layout).
//!
//! Runs the built binary twice per case (`f2m tables`, then `f2m synth` writing both the
//! recording and the tensors), reads the recording with the runtime's reader, remaps each
//! payload with the runtime's `Remapper` from the `f2m tables` table, and compares.

use std::path::PathBuf;

use f2m_runtime::lens::file::parse_toml;
use f2m_runtime::recording::Reader;
use f2m_runtime::remap::{RemapTable, Remapper};
use f2m_runtime::smpl::rotation::axis_angle_to_mat3;
use f2m_runtime::table::TableFile;
use glam::Vec3;

mod common;
use common::f2m_output as f2m;

fn tmp(name: &str) -> PathBuf {
    common::scratch_dir("synth_tensors").join(name)
}

fn ok(args: &[&str]) {
    let o = f2m(args);
    assert!(
        o.status.success(),
        "f2m {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn npz_f32(z: &mut npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>, name: &str, shape: &[u64]) -> Vec<f32> {
    let a = z.by_name(name).unwrap().unwrap_or_else(|| panic!("labels.npz has no {name}"));
    assert_eq!(a.shape(), shape, "{name}");
    a.into_vec::<f32>().unwrap()
}

fn npz_i64(z: &mut npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>, name: &str, n: u64) -> Vec<i64> {
    let a = z.by_name(name).unwrap().unwrap_or_else(|| panic!("labels.npz has no {name}"));
    assert_eq!(a.shape(), &[n], "{name}");
    a.into_vec::<i64>().unwrap()
}

/// Render `frames` frames with `extra` args to a recording and tensors, and check them.
fn check_case(tag: &str, lens: &str, extra: &[&str], frames: u32) {
    let tables = tmp(&format!("{tag}_tables"));
    ok(&[
        "tables",
        "--calib",
        lens,
        "--model",
        "tests/fixtures/random_edge.onnx",
        "--out",
        tables.to_str().unwrap(),
    ]);
    let rec_path = tmp(&format!("{tag}.f2mrec"));
    let dir = tmp(&format!("{tag}_tensors"));
    let n = frames.to_string();
    let mut args = vec![
        "synth",
        "--quiet",
        "--lens",
        lens,
        "--frames",
        &n,
        "--subjects",
        "2",
        "--seed",
        "4",
        "--out",
        rec_path.to_str().unwrap(),
        "--train-tensors",
        dir.to_str().unwrap(),
        "--tables",
        tables.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ok(&args);

    // The runtime's remap of the recording's frames.
    let tf = TableFile::open(tables.join("remap.f2mt")).unwrap();
    let t = tf.table();
    let view = RemapTable::from_table(&t).unwrap();
    let (ow, oh) = view.out_size();
    let mut rec = Reader::open(&rec_path).unwrap();
    assert_eq!(rec.frame_count(), frames);
    let calib = parse_toml(rec.calibration_toml(), "header", None).unwrap();
    let mut buf = Vec::new();
    let first = rec.read_frame(0, &mut buf).unwrap().meta.layout;
    let mut remapper = Remapper::new(view, first).unwrap();
    let mut expect = vec![0u8; remapper.rgb8_len()];

    let bytes = std::fs::read(dir.join("images.npy")).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    assert_eq!(npy.shape(), &[u64::from(frames), u64::from(oh), u64::from(ow), 3]);
    let images: Vec<u8> = npy.into_vec().unwrap();
    let per = (ow * oh * 3) as usize;

    let mut z = npyz::npz::NpzArchive::open(dir.join("labels.npz")).unwrap();
    let nf = u64::from(frames);
    let rotmats = npz_f32(&mut z, "rotmats", &[nf, 24, 3, 3]);
    let betas = npz_f32(&mut z, "betas", &[nf, 10]);
    let cam_t = npz_f32(&mut z, "cam_t_m", &[nf, 3]);
    let joints = npz_f32(&mut z, "joints_in_cam_m", &[nf, 24, 3]);
    let j2d = npz_f32(&mut z, "joints_2d_px", &[nf, 24, 2]);
    let lensv = npz_f32(&mut z, "lens", &[nf, 8]);
    let wh = npz_f32(&mut z, "fisheye_wh", &[nf, 2]);
    let in_image = npz_i64(&mut z, "in_image", nf);
    let visible = npz_i64(&mut z, "visible", nf);
    let subject = npz_i64(&mut z, "subject_id", nf);

    let mut worst_rot = 0.0f32;
    for i in 0..frames {
        let f = rec.read_frame(i, &mut buf).unwrap();
        let gt = f.ground_truth.unwrap();
        remapper.remap_rgb8(f.payload, &mut expect).unwrap();
        let k = i as usize;
        assert!(
            images[k * per..(k + 1) * per] == expect[..],
            "{tag}: frame {i}: images.npy differs from the runtime's remap of the recording"
        );
        for (jn, aa) in gt.pose_axis_angle.iter().enumerate() {
            let m = axis_angle_to_mat3(Vec3::from_array(*aa)).unwrap();
            for r in 0..3 {
                for c in 0..3 {
                    let stored = rotmats[((k * 24 + jn) * 3 + r) * 3 + c];
                    worst_rot = worst_rot.max((stored - m.col(c)[r]).abs());
                }
            }
        }
        assert_eq!(&betas[k * 10..k * 10 + 10], &gt.betas[..]);
        assert_eq!(&cam_t[k * 3..k * 3 + 3], &gt.transl_m[..]);
        let flat: Vec<f32> = gt.joints_in_cam_m.iter().flatten().copied().collect();
        assert_eq!(&joints[k * 72..k * 72 + 72], &flat[..]);
        let flat: Vec<f32> = gt.joints_2d_px.iter().flatten().copied().collect();
        for (a, b) in j2d[k * 48..k * 48 + 48].iter().zip(flat.iter()) {
            assert!(a == b || (a.is_nan() && b.is_nan()), "{tag}: frame {i}: 2D {a} vs {b}");
        }
        assert_eq!(in_image[k], i64::from(gt.in_image));
        assert_eq!(visible[k], i64::from(gt.visible));
        assert_eq!(subject[k], i64::from(gt.subject_id));
        assert_eq!(wh[k * 2..k * 2 + 2], [calib.width_px as f32, calib.height_px as f32]);
    }
    assert!(worst_rot < 1e-5, "{tag}: rotmats vs the stored axis-angle: {worst_rot}");
    // The lens vector: fx fy cx cy k1..k4 of the recording's lens.
    let v = &lensv[..8];
    match &calib.lens {
        f2m_runtime::lens::Lens::Equidistant(l) => {
            assert_eq!(v, [l.f_px as f32, l.f_px as f32, l.cx_px as f32, l.cy_px as f32, 0.0, 0.0, 0.0, 0.0]);
        }
        f2m_runtime::lens::Lens::KannalaBrandt(l) => {
            assert_eq!(v[..4], [l.fx_px as f32, l.fy_px as f32, l.cx_px as f32, l.cy_px as f32]);
            assert_eq!(v[4..], [l.k[0] as f32, l.k[1] as f32, l.k[2] as f32, l.k[3] as f32]);
        }
        other => panic!("unexpected lens {}", other.model_name()),
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["n"], frames);
    assert_eq!(meta["input_hw"], serde_json::json!([oh, ow]));
    assert_eq!(meta["subjects"], 2);
    assert!(meta["style"].is_string() && meta["seed"] == 4 && meta["lens"]["fx"].is_number());
    // No temporary files left behind.
    for e in std::fs::read_dir(&dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.ends_with(".tmp"), "{tag}: {name} left behind");
    }
    // Something was drawn inside the lens image.
    let mean = images.iter().map(|&b| f64::from(b)).sum::<f64>() / images.len() as f64;
    assert!(mean > 10.0, "{tag}: equirect images nearly black ({mean})");
}

#[test]
fn tensors_equal_the_runtime_remap_of_the_recording_default_lens() {
    check_case("default", "calib/default.toml", &[], 5);
}

#[test]
fn tensors_equal_the_runtime_remap_of_the_recording_heldout_lens_yuyv() {
    check_case(
        "heldout",
        "calib/heldout_lens.toml",
        &["--format", "yuyv", "--style", "heldout", "--split", "test"],
        4,
    );
}

#[test]
fn tensors_without_a_recording_are_deterministic_and_model_geometry_matches_tables() {
    let tables = tmp("det_tables");
    ok(&[
        "tables",
        "--calib",
        "calib/train_kb_185.toml",
        "--model",
        "tests/fixtures/random_edge.onnx",
        "--out",
        tables.to_str().unwrap(),
    ]);
    let (a, b, c) = (tmp("det_a"), tmp("det_b"), tmp("det_c"));
    // A previous set in the directory is replaced, its meta.json included.
    std::fs::create_dir_all(&c).unwrap();
    std::fs::write(c.join("meta.json"), "{\"n\": 999}").unwrap();
    let base = ["synth", "--quiet", "--lens", "calib/train_kb_185.toml", "--frames", "3", "--seed", "9"];
    for (dir, src) in [(&a, ["--tables", tables.to_str().unwrap()]), (&b, ["--tables", tables.to_str().unwrap()]), (&c, ["--model", "tests/fixtures/random_edge.onnx"])] {
        let mut args: Vec<&str> = base.to_vec();
        args.extend(["--train-tensors", dir.to_str().unwrap()]);
        args.extend(src);
        ok(&args);
    }
    for name in ["images.npy", "labels.npz"] {
        let x = std::fs::read(a.join(name)).unwrap();
        assert!(x == std::fs::read(b.join(name)).unwrap(), "{name}: two equal runs differ");
        // --model builds the same table as `f2m tables` did.
        assert!(x == std::fs::read(c.join(name)).unwrap(), "{name}: --model differs from --tables");
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["n"], 3);
}

#[test]
fn bad_tensor_arguments_give_clear_errors() {
    let dir = tmp("bad");
    let o = f2m(&["synth", "--frames", "2", "--train-tensors", dir.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--tables") || e.contains("remap_source"), "{e}");
    // Tables built for another lens: named file, field and both fingerprints.
    let tables = tmp("bad_tables");
    ok(&[
        "tables",
        "--calib",
        "calib/default.toml",
        "--model",
        "tests/fixtures/random_edge.onnx",
        "--out",
        tables.to_str().unwrap(),
    ]);
    let o = f2m(&[
        "synth",
        "--lens",
        "calib/heldout_lens.toml",
        "--frames",
        "2",
        "--train-tensors",
        dir.to_str().unwrap(),
        "--tables",
        tables.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("remap.f2mt") && e.contains("`calibration`"), "{e}");
    assert!(!dir.join("meta.json").exists());
    // Neither a recording nor tensors.
    let o = f2m(&["synth", "--frames", "2"]);
    assert!(!o.status.success());
}
