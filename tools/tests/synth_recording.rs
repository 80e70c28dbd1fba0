//! `f2m synth` end to end: determinism and ground-truth consistency of the recording.
//!
//! Runs the built binary, reads the recording back with the runtime's reader, and checks
//! every frame against independent computations: the joint decoder applied to the
//! stored SMPL parameters, the lens (from the header's calibration text) applied to the
//! stored 3D joints, and the stored mount against the decoder's head frame.

use std::path::{Path, PathBuf};
use std::process::Command;

use f2m_runtime::lens::file::parse_toml;
use f2m_runtime::recording::{gt_flags, to_rgb8, Reader};
use f2m_runtime::smpl::rotation::axis_angle_to_mat3;
use f2m_runtime::smpl::{BodyModel, HEAD_JOINT};
use glam::{Affine3A, Mat3, Vec3};

mod common;
use common::{root};

fn tmp(name: &str) -> PathBuf {
    common::scratch_dir("synth_test").join(name)
}

fn synth(out: &Path, extra: &[&str]) {
    let status = Command::new(env!("CARGO_BIN_EXE_f2m"))
        .current_dir(root())
        .args(["synth", "--quiet", "--force", "--out"])
        .arg(out)
        .args(extra)
        .status()
        .unwrap();
    assert!(status.success(), "f2m synth {extra:?} failed: {status}");
}

#[test]
fn an_existing_recording_is_never_replaced_without_force_nor_cut_by_a_failure() {
    let out = tmp("keep.f2mrec");
    synth(&out, &["--frames", "2", "--size", "64x48"]);
    let before = std::fs::read(&out).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_f2m"))
        .current_dir(root())
        .args(["synth", "--quiet", "--frames", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("already exists") && stderr.contains("--force"), "{stderr}");
    assert_eq!(std::fs::read(&out).unwrap(), before, "the recording was touched");
    // A run that fails midway (a body model that does not load) leaves it intact too.
    let o = Command::new(env!("CARGO_BIN_EXE_f2m"))
        .current_dir(root())
        .args(["synth", "--quiet", "--force", "--frames", "3", "--body", "no/such/body.npz", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert_eq!(std::fs::read(&out).unwrap(), before, "a failed run replaced the recording");
}

#[test]
fn same_seed_gives_identical_bytes_and_other_seeds_differ() {
    let args = [
        "--frames",
        "12",
        "--subjects",
        "3",
        "--seed",
        "7",
        "--size",
        "96x96",
    ];
    let (a, b, c) = (
        tmp("det_a.f2mrec"),
        tmp("det_b.f2mrec"),
        tmp("det_c.f2mrec"),
    );
    synth(&a, &args);
    synth(&b, &args);
    synth(
        &c,
        &[
            "--frames",
            "12",
            "--subjects",
            "3",
            "--seed",
            "8",
            "--size",
            "96x96",
        ],
    );
    let (ba, bb, bc) = (
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        std::fs::read(&c).unwrap(),
    );
    assert!(ba.len() > 12 * 96 * 96 * 3);
    assert!(ba == bb, "two runs with the same arguments differ");
    assert!(ba != bc, "a different seed gave the same recording");
}

#[test]
fn ground_truth_is_consistent_with_decoder_lens_and_mount() {
    let out = tmp("gt.f2mrec");
    synth(
        &out,
        &[
            "--frames",
            "60",
            "--subjects",
            "4",
            "--seed",
            "3",
            "--size",
            "128x128",
            "--split",
            "val",
        ],
    );
    let body = BodyModel::load(&root().join("models/body/open_body.npz")).unwrap();
    let decoder = body.joint_decoder();
    let mut rec = Reader::open(&out).unwrap();
    assert_eq!(rec.frame_count(), 60);
    let calib = parse_toml(rec.calibration_toml(), "header", None).unwrap();
    assert_eq!((calib.width_px, calib.height_px), (128, 128));
    assert_eq!(rec.header().meta("split"), Some("val"));
    let mut buf = Vec::new();
    let mut rgb = vec![0u8; 128 * 128 * 3];
    let (mut worst_3d_m, mut worst_2d_px, mut worst_head) = (0.0f32, 0.0f32, 0.0f32);
    let mut in_image_joints = 0u32;
    let mut subjects = Vec::new();
    let mut last_ts = None;
    for i in 0..rec.frame_count() {
        let f = rec.read_frame(i, &mut buf).unwrap();
        let gt = f
            .ground_truth
            .expect("every synthetic frame has ground truth");
        assert_eq!(f.meta.layout.width_px, 128);
        to_rgb8(&f.meta.layout, f.payload, &mut rgb).unwrap();
        // Not a blank frame: the body and the room are there.
        let mean = rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / rgb.len() as f64;
        assert!(mean > 15.0, "frame {i} is nearly black ({mean})");
        if let Some(t) = last_ts {
            assert!(f.meta.ts_capture_ns > t);
        }
        last_ts = Some(f.meta.ts_capture_ns);
        assert!(
            gt.subject_id >= 1_000_000 && gt.subject_id < 2_000_000,
            "val subjects are 1_000_000 + index"
        );
        if !subjects.contains(&gt.subject_id) {
            subjects.push(gt.subject_id);
        }
        assert!(gt.flags & gt_flags::MOUNT_KNOWN != 0);

        // 3D: the decoder applied to the stored parameters.
        let mut rot = [Mat3::IDENTITY; 24];
        for (r, aa) in rot.iter_mut().zip(gt.pose_axis_angle.iter()) {
            *r = axis_angle_to_mat3(Vec3::from_array(*aa)).unwrap();
        }
        let mut joints = [Vec3::ZERO; 24];
        let mut frames = [Affine3A::IDENTITY; 24];
        decoder
            .decode_joints_and_frames(&gt.betas, &rot, &mut joints, &mut frames)
            .unwrap();
        let transl = Vec3::from_array(gt.transl_m);
        for (j, stored) in joints.iter().zip(gt.joints_in_cam_m.iter()) {
            worst_3d_m = worst_3d_m.max((*j + transl - Vec3::from_array(*stored)).length());
        }
        // 2D: the recording's own lens applied to the stored 3D joints.
        for (k, (p3, p2)) in gt
            .joints_in_cam_m
            .iter()
            .zip(gt.joints_2d_px.iter())
            .enumerate()
        {
            match calib.lens.project(Vec3::from_array(*p3)) {
                Some(px) => {
                    worst_2d_px = worst_2d_px.max((px - glam::Vec2::from_array(*p2)).length());
                    let inside = px.x >= 0.0 && px.y >= 0.0 && px.x < 128.0 && px.y < 128.0;
                    assert_eq!(gt.in_image & (1 << k) != 0, inside, "frame {i} joint {k}");
                }
                None => {
                    assert!(
                        p2[0].is_nan() && gt.in_image & (1 << k) == 0,
                        "frame {i} joint {k}"
                    );
                }
            }
        }
        in_image_joints += gt.in_image.count_ones();
        // Mount: the stored cam_from_head is the decoder's head frame in the camera frame.
        let head_in_cam = Affine3A::from_translation(transl) * frames[HEAD_JOINT];
        let c = gt.cam_from_head;
        let stored = Affine3A::from_mat3_translation(
            Mat3::from_cols_array_2d(&[
                [c[0][0], c[1][0], c[2][0]],
                [c[0][1], c[1][1], c[2][1]],
                [c[0][2], c[1][2], c[2][2]],
            ]),
            Vec3::new(c[0][3], c[1][3], c[2][3]),
        );
        for p in [Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z] {
            worst_head = worst_head
                .max((head_in_cam.transform_point3(p) - stored.transform_point3(p)).length());
        }
        // The camera looks down at the body: the pelvis is in front of the lens.
        assert!(
            gt.joints_in_cam_m[0][2] > 0.0,
            "frame {i}: pelvis behind the camera"
        );
    }
    assert!(
        worst_3d_m < 1e-4,
        "decoder vs stored joints: {worst_3d_m} m"
    );
    assert!(
        worst_2d_px < 1e-3,
        "lens vs stored 2D joints: {worst_2d_px} px"
    );
    assert!(
        worst_head < 1e-4,
        "mount vs decoded head frame: {worst_head} m"
    );
    assert_eq!(subjects.len(), 4);
    // Most joints are in view of a downward fisheye.
    assert!(
        in_image_joints > 60 * 24 / 2,
        "only {in_image_joints} joints in the image"
    );
}

#[test]
fn grey_and_yuyv_frames_decode() {
    for (fmt, bpp) in [("grey", 1usize), ("yuyv", 2)] {
        let out = tmp(&format!("fmt_{fmt}.f2mrec"));
        synth(&out, &["--frames", "2", "--size", "64x48", "--format", fmt]);
        let mut rec = Reader::open(&out).unwrap();
        let mut buf = Vec::new();
        let f = rec.read_frame(1, &mut buf).unwrap();
        assert_eq!(f.payload.len(), 64 * 48 * bpp);
        let mut rgb = vec![0u8; 64 * 48 * 3];
        to_rgb8(&f.meta.layout, f.payload, &mut rgb).unwrap();
        assert!(rgb.iter().any(|&v| v > 40));
    }
}

#[test]
fn heldout_style_renders_the_same_ground_truth_in_another_look() {
    let args = [
        "--frames", "24", "--subjects", "4", "--seed", "11", "--size", "96x96", "--split", "test",
    ];
    let (a, b) = (tmp("style_train.f2mrec"), tmp("style_heldout.f2mrec"));
    synth(&a, &args);
    let mut held_args = args.to_vec();
    held_args.extend(["--style", "heldout"]);
    synth(&b, &held_args);
    let (mut ra, mut rb) = (Reader::open(&a).unwrap(), Reader::open(&b).unwrap());
    assert_eq!(rb.header().meta("style"), Some("heldout"));
    assert_eq!(ra.frame_count(), rb.frame_count());
    let (mut bufa, mut bufb) = (Vec::new(), Vec::new());
    let mut diff_sum = 0.0f64;
    let mut n = 0usize;
    for i in 0..ra.frame_count() {
        let fa = ra.read_frame(i, &mut bufa).unwrap();
        let fb = rb.read_frame(i, &mut bufb).unwrap();
        let (ga, gb) = (fa.ground_truth.unwrap(), fb.ground_truth.unwrap());
        assert_eq!(ga.subject_id, gb.subject_id);
        assert_eq!(ga.betas, gb.betas, "frame {i}");
        assert_eq!(ga.pose_axis_angle, gb.pose_axis_angle, "frame {i}");
        assert_eq!(ga.transl_m, gb.transl_m, "frame {i}");
        assert_eq!(ga.cam_from_head, gb.cam_from_head, "frame {i}: the jittered mount");
        for (x, y) in fa.payload.iter().zip(fb.payload.iter()) {
            diff_sum += (f64::from(*x) - f64::from(*y)).abs();
            n += 1;
        }
    }
    let mean = diff_sum / n as f64;
    assert!(mean > 15.0, "the two styles look alike: mean |difference| {mean:.1} levels");
}

#[test]
fn the_mount_moves_from_frame_to_frame_around_the_subjects() {
    let out = tmp("jitter.f2mrec");
    synth(&out, &["--frames", "30", "--subjects", "1", "--seed", "2", "--size", "64x64"]);
    let mut rec = Reader::open(&out).unwrap();
    let mut buf = Vec::new();
    let t = |i: u32, rec: &mut Reader, buf: &mut Vec<u8>| {
        let c = rec.read_frame(i, buf).unwrap().ground_truth.unwrap().cam_from_head;
        Vec3::new(c[0][3], c[1][3], c[2][3])
    };
    let first = t(0, &mut rec, &mut buf);
    let mut moved = 0.0f32;
    for i in 1..30 {
        let p = t(i, &mut rec, &mut buf);
        moved = moved.max((p - first).length());
        assert!((p - first).length() < 0.01, "frame {i}: the mount wobbles by millimetres, not {:?}", p - first);
    }
    assert!(moved > 1e-5, "the mount never moved");
}

/// A recording made through a calibration in any accepted format stores one that parses
/// on its own (the same lens and mount: the same fingerprint) and replays: an OpenCV
/// fisheye YAML, an OCamCalib file and TOMLs that import them are written as TOML; a
/// self-contained TOML is kept as given.
#[test]
fn every_calibration_format_gives_a_recording_that_replays() {
    for lens in [
        "calib/opencv_fisheye_example.yaml",
        "calib/ocam_example_calib_results.txt",
        "calib/headset_opencv.toml",
        "calib/headset_ocam.toml",
        "calib/kannala_brandt_example.toml",
    ] {
        let want = f2m_runtime::lens::Calibration::load(root().join(lens)).unwrap();
        let out = tmp(&format!("fmt_{}.f2mrec", lens.replace(['/', '.'], "_")));
        synth(&out, &["--frames", "2", "--lens", lens]);
        let reader = Reader::open(&out).unwrap();
        let text = reader.calibration_toml();
        let got = parse_toml(text, "stored", None).unwrap_or_else(|e| panic!("{lens}: stored calibration: {e}\n{text}"));
        assert_eq!(got.fingerprint(), want.fingerprint(), "{lens}: stored calibration differs:\n{text}");
        if lens.ends_with("kannala_brandt_example.toml") {
            let given = std::fs::read_to_string(root().join(lens)).unwrap();
            assert_eq!(text, given, "a self-contained TOML is stored as given");
        }
        let o = Command::new(env!("CARGO_BIN_EXE_f2m"))
            .current_dir(root())
            .args(["replay", "--quiet", "--frames", "1"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{lens}: f2m replay failed: {}", String::from_utf8_lossy(&o.stderr));
    }
}
