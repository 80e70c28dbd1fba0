//! The authors' published checkpoint, converted: parity of the graph tract runs with the
//! authors' own model code, and the root-relative pipeline path.
//!
//! `tests/fixtures/official_reduced.onnx` is `import_official` of the seeded
//! official-layout checkpoint (`models/fish2mesh/official/random_ckpt.py --config
//! reduced --seed 0`: the official architecture and key layout, narrow and shallow);
//! `tests/golden/official_reduced.npz` holds the official `EgoHMR_pos`'s outputs for
//! seeded RGB8 inputs (`models/fish2mesh/official/make_golden.py`): the 229 values, the
//! SMPL joints through the open body model with the raw matrices (as the official forward
//! does, `pose2rot=False`), and with each matrix's nearest rotation (what the runtime
//! emits). Tolerances: max |tract - official| / max |official| <= 1e-4 on the 229 values,
//! 1e-4 m on the joints. The same counting allocator as `pipeline_alloc.rs` checks the
//! rotmat229 decode allocates nothing.
//!
//! The full published configuration (a ~30 MB graph, not committed) is checked by hand
//! with the same test: `F2M_OFFICIAL_ONNX=o.onnx F2M_OFFICIAL_GOLDEN=golden_full.npz
//! cargo test --release -p f2m-tests --test official_parity tract_matches` (both written
//! by the commands in `docs/official-checkpoint.md`, "Parity").

use f2m_runtime::infer::{Engine, Shapes};
use f2m_runtime::link::wire::FLAG_ROOT_RELATIVE;
use f2m_runtime::model::meta::{ModelMeta, OutputForm};
use f2m_runtime::pipeline::Pose;
use f2m_runtime::remap::{IMAGENET_MEAN, IMAGENET_STD};
use f2m_runtime::smpl::npz::Npz;
use f2m_runtime::smpl::rotation::nearest_rotation;
use f2m_runtime::smpl::{Mat3, Vec3, NUM_BETAS, NUM_JOINTS};

#[global_allocator]
static A: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;

/// The allocations the calling thread makes in `f`.
fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let (r, allocs, _) = f2m_tests::alloc::counted(f);
    (r, allocs)
}

const N_OUT: usize = 229;
const REL_TOL: f64 = 1e-4;
const JOINT_TOL_M: f64 = 1e-4;

fn fixture() -> std::path::PathBuf {
    match std::env::var_os("F2M_OFFICIAL_ONNX") {
        Some(p) => p.into(),
        None => f2m_tests::workspace_root().join("tests/fixtures/official_reduced.onnx"),
    }
}

struct Golden {
    n: usize,
    pixels: Vec<i64>,
    params: Vec<f64>,
    joints_raw: Vec<f64>,
    joints_ortho: Vec<f64>,
    rotations_ortho: Vec<f64>,
    raw_ortho_dev: Vec<f64>,
}

fn golden() -> Golden {
    let path = match std::env::var_os("F2M_OFFICIAL_GOLDEN") {
        Some(p) => p.into(),
        None => f2m_tests::golden("official_reduced.npz"),
    };
    let mut z = Npz::open(&path).unwrap();
    let pixels = z.i64("pixels").unwrap();
    let n = pixels.shape[0];
    assert_eq!(pixels.shape, [n, 3, 224, 224]);
    let params = z.f64("params").unwrap();
    assert_eq!(params.shape, [n, N_OUT]);
    let joints_raw = z.f64("joints_raw").unwrap();
    assert_eq!(joints_raw.shape, [n, NUM_JOINTS, 3]);
    let joints_ortho = z.f64("joints_ortho").unwrap();
    let rotations_ortho = z.f64("rotations_ortho").unwrap();
    assert_eq!(rotations_ortho.shape, [n, NUM_JOINTS, 3, 3]);
    let raw_ortho_dev = z.f64("raw_ortho_dev").unwrap();
    Golden {
        n,
        pixels: pixels.data,
        params: params.data,
        joints_raw: joints_raw.data,
        joints_ortho: joints_ortho.data,
        rotations_ortho: rotations_ortho.data,
        raw_ortho_dev: raw_ortho_dev.data,
    }
}

/// The 24 row-major raw matrices of a `rotmat229` output.
fn raw_matrices(p: &[f32]) -> [Mat3; NUM_JOINTS] {
    core::array::from_fn(|j| {
        let m: [f32; 9] = core::array::from_fn(|k| p[9 * j + k]);
        Mat3::from_cols_array(&m).transpose()
    })
}

fn worst_joint(got: &[Vec3; NUM_JOINTS], want: &[f64]) -> f64 {
    got.iter()
        .enumerate()
        .map(|(j, p)| {
            let d = [p.x as f64 - want[3 * j], p.y as f64 - want[3 * j + 1], p.z as f64 - want[3 * j + 2]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn tract_matches_the_official_code() {
    let g = golden();
    let meta = ModelMeta::from_onnx(fixture()).unwrap();
    assert_eq!(meta.output, OutputForm::Rotmat229);
    let mut engine = Engine::load(fixture(), Shapes { input_h: 224, input_w: 224, epe: None }).unwrap();
    assert_eq!(engine.n_params(), N_OUT);
    let decoder = f2m_tests::pipeline::open_body_decoder();
    let plane = 224 * 224;
    println!("sample  params max rel   joints raw (m)   joints ortho (m)   |M-R|_F tract / official");
    for k in 0..g.n {
        {
            let image = engine.image_mut().unwrap();
            for c in 0..3 {
                for i in 0..plane {
                    let p = g.pixels[(k * 3 + c) * plane + i] as f32;
                    image[c * plane + i] = (p / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
                }
            }
        }
        let mut out = [0f32; N_OUT];
        engine.run(&mut out).unwrap();
        let want = &g.params[k * N_OUT..(k + 1) * N_OUT];
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let rel = out.iter().zip(want).map(|(a, b)| (*a as f64 - b).abs()).fold(0.0, f64::max) / scale;

        let betas: [f32; NUM_BETAS] = core::array::from_fn(|i| out[216 + i]);
        let raw = raw_matrices(&out);
        let mut joints = [Vec3::ZERO; NUM_JOINTS];
        decoder.decode_joints(&betas, &raw, &mut joints).unwrap();
        let j_raw = worst_joint(&joints, &g.joints_raw[k * 72..(k + 1) * 72]);

        let mut ortho = [Mat3::IDENTITY; NUM_JOINTS];
        let mut dev = 0.0f64;
        for j in 0..NUM_JOINTS {
            ortho[j] = nearest_rotation(raw[j]).unwrap();
            let d = raw[j] - ortho[j];
            dev = dev.max((d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared()).sqrt() as f64);
            let want_r = &g.rotations_ortho[(k * NUM_JOINTS + j) * 9..];
            let got_r = ortho[j].transpose().to_cols_array(); // row-major
            for (a, b) in got_r.iter().zip(want_r) {
                assert!((*a as f64 - b).abs() < 1e-4, "sample {k} joint {j}: nearest rotation differs");
            }
        }
        decoder.decode_joints(&betas, &ortho, &mut joints).unwrap();
        let j_ortho = worst_joint(&joints, &g.joints_ortho[k * 72..(k + 1) * 72]);
        println!("{k:6}  {rel:14.3e}  {j_raw:15.3e}  {j_ortho:17.3e}   {dev:.4} / {:.4}", g.raw_ortho_dev[k]);
        assert!(rel <= REL_TOL, "sample {k}: params max rel {rel:e}");
        assert!(j_raw <= JOINT_TOL_M, "sample {k}: raw-matrix joints differ by {j_raw:e} m");
        assert!(j_ortho <= JOINT_TOL_M, "sample {k}: orthonormalised joints differ by {j_ortho:e} m");
        assert!((dev - g.raw_ortho_dev[k]).abs() < 1e-4);
    }
}

#[test]
fn pipeline_marks_the_pose_root_relative() {
    let (builder, layout) = f2m_tests::pipeline::default_calibration(&fixture());
    let (w, h) = (layout.width_px, layout.height_px);
    let (mut pipeline, report) = builder.build(layout).unwrap();
    assert_eq!(report.input_hw, (224, 224));
    assert_eq!(pipeline.output_form(), OutputForm::Rotmat229);
    let frame: Vec<u8> = (0..(2 * w * h) as usize).map(|i| (i * 7 % 251) as u8).collect();
    let mut pose = Pose::default();
    // tract's own scratch space grows over the first runs: warm up, then compare each
    // frame with a bare run of the same graph (as pipeline_alloc.rs does).
    for s in 0..3 {
        pipeline.process(&layout, &frame, s, 5, &mut pose).unwrap();
    }
    let mut params = [0f32; N_OUT];
    let mut worst_extra = i64::MIN;
    for s in 0..4 {
        let (r, allocs_full) = counted(|| pipeline.process(&layout, &frame, 10 + s, 6, &mut pose));
        r.unwrap();
        let (r, allocs_bare) = counted(|| pipeline.engine_mut().run(&mut params));
        r.unwrap();
        worst_extra = worst_extra.max(allocs_full as i64 - allocs_bare as i64);
    }
    assert!(worst_extra <= 0, "the rotmat229 pipeline allocated {worst_extra} blocks beyond tract's own");

    assert!(pose.root_relative && pose.cam_t_m == Vec3::ZERO);
    assert_eq!(pose.joints_in_cam_m[0], Vec3::ZERO);
    assert!(pose.joints_in_cam_m.iter().all(|j| j.is_finite()));
    assert!(pose.joints_2d_px.iter().all(|p| p.is_nan()));
    assert!(pose.raw_rot_dev > 0.1, "random weights give far-from-orthonormal matrices");
    for r in &pose.rotations {
        assert!((r.determinant() - 1.0).abs() < 1e-5);
        assert!((*r * r.transpose() - Mat3::IDENTITY).abs_diff_eq(Mat3::ZERO, 1e-5));
    }
    // The head-frame joints are the camera-frame ones turned by the mount, not moved.
    let head_rot = Mat3::from(pipeline.calibration().cam_from_head.head_from_cam().matrix3);
    for j in 0..NUM_JOINTS {
        assert!((pose.joints_in_head_m[j] - head_rot * pose.joints_in_cam_m[j]).length() < 1e-5);
    }
    let packet = pipeline.link_packet(&pose);
    assert!(packet.root_relative);
    let repr = f2m_runtime::link::wire::Repr {
        sequence: 1,
        ts_emit_ns: 7,
        message: f2m_runtime::link::wire::Message::Pose(packet),
    };
    assert_ne!(repr.message.flags() & FLAG_ROOT_RELATIVE, 0);
    // No joints_aux: the confidence is unknown; no projection: no joint in view.
    assert!(pose.confidence.is_none() && pose.aux_disagreement_m.is_none());
    assert_eq!(packet.confidence, f2m_runtime::link::CONFIDENCE_UNKNOWN);
    assert_eq!(packet.in_view_mask, Some(0));
    let mut bytes = [0u8; f2m_runtime::link::MAX_PACKET_LEN];
    let encoded = repr.write_to(&mut bytes);
    assert_eq!(encoded.len(), f2m_runtime::link::MAX_PACKET_LEN);
    assert_eq!(f2m_runtime::link::wire::Repr::from_bytes(encoded), Ok(repr));
}
