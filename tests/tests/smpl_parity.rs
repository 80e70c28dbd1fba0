//! SMPL parity against the `smplx` package: `tests/golden/smpl_parity.npz` holds smplx's
//! `lbs` output for the committed `models/body/open_body.npz` (generator:
//! `tests/peers/smplx/make_golden.py`). For every parameter set, the joint decoder's joints
//! and the full skinning's joints and vertices must match to 1e-5 m, with the rotations
//! built by the runtime's own Rodrigues.

use f2m_runtime::smpl::npz::Npz;
use f2m_runtime::smpl::rotation::axis_angle_pose_to_mat3;
use f2m_runtime::smpl::{BodyModel, JointDecoder, Mat3, Vec3, NUM_BETAS, NUM_JOINTS};

const TOL_M: f64 = 1e-5;

struct Golden {
    n: usize,
    v: usize,
    betas: Vec<f64>,
    pose: Vec<f64>,
    transl: Vec<f64>,
    joints: Vec<f64>,
    vertices: Vec<f64>,
    rest_joints: Vec<f64>,
}

fn load_golden() -> Golden {
    let path = f2m_tests::golden("smpl_parity.npz");
    let mut npz = Npz::open(&path).unwrap();
    let betas = npz.f64("betas").unwrap();
    let n = betas.shape[0];
    assert_eq!(betas.shape, [n, NUM_BETAS]);
    let pose = npz.f64("pose_axis_angle").unwrap();
    assert_eq!(pose.shape, [n, NUM_JOINTS, 3]);
    let transl = npz.f64("transl").unwrap();
    assert_eq!(transl.shape, [n, 3]);
    let joints = npz.f64("joints").unwrap();
    assert_eq!(joints.shape, [n, NUM_JOINTS, 3]);
    let vertices = npz.f64("vertices").unwrap();
    let v = vertices.shape[1];
    assert_eq!(vertices.shape, [n, v, 3]);
    let rest_joints = npz.f64("rest_joints").unwrap();
    assert_eq!(rest_joints.shape, [NUM_JOINTS, 3]);
    assert!(n >= 1);
    Golden {
        n,
        v,
        betas: betas.data,
        pose: pose.data,
        transl: transl.data,
        joints: joints.data,
        vertices: vertices.data,
        rest_joints: rest_joints.data,
    }
}

fn body() -> BodyModel {
    BodyModel::load(&f2m_tests::models("body/open_body.npz")).unwrap()
}

fn params(g: &Golden, i: usize) -> ([f32; NUM_BETAS], [Mat3; NUM_JOINTS], Vec3) {
    let betas = core::array::from_fn(|k| g.betas[i * NUM_BETAS + k] as f32);
    let aa: [Vec3; NUM_JOINTS] = core::array::from_fn(|j| {
        let o = (i * NUM_JOINTS + j) * 3;
        Vec3::new(g.pose[o] as f32, g.pose[o + 1] as f32, g.pose[o + 2] as f32)
    });
    let mut rots = [Mat3::IDENTITY; NUM_JOINTS];
    axis_angle_pose_to_mat3(&aa, &mut rots).unwrap();
    let transl = Vec3::new(g.transl[i * 3] as f32, g.transl[i * 3 + 1] as f32, g.transl[i * 3 + 2] as f32);
    (betas, rots, transl)
}

fn dist(a: Vec3, b: &[f64]) -> f64 {
    let d = [a.x as f64 - b[0], a.y as f64 - b[1], a.z as f64 - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

#[test]
fn rest_joints_match_smplx() {
    let g = load_golden();
    let body = body();
    let dec = JointDecoder::from_body(&body);
    let worst = dec.rest_joints_m().iter().enumerate().map(|(j, p)| dist(*p, &g.rest_joints[j * 3..])).fold(0.0, f64::max);
    println!("rest joints: max diff {worst:.3e} m");
    assert!(worst <= TOL_M, "rest joints differ by {worst:e} m");
}

#[test]
fn joint_decoder_matches_smplx_joints() {
    let g = load_golden();
    let dec = JointDecoder::from_body(&body());
    // Through the flash blob, as the device gets it.
    let mut blob = vec![0u8; JointDecoder::BLOB_LEN];
    dec.to_blob(&mut blob).unwrap();
    let dec = JointDecoder::from_blob(&blob).unwrap();
    let mut worst = 0.0f64;
    for i in 0..g.n {
        let (betas, rots, transl) = params(&g, i);
        let mut joints = [Vec3::ZERO; NUM_JOINTS];
        dec.decode_joints(&betas, &rots, &mut joints).unwrap();
        for (j, p) in joints.iter().enumerate() {
            let d = dist(*p + transl, &g.joints[(i * NUM_JOINTS + j) * 3..]);
            assert!(d <= TOL_M, "set {i} joint {j}: {d:e} m");
            worst = worst.max(d);
        }
    }
    println!("joint decoder: {} sets, max joint diff {worst:.3e} m", g.n);
}

#[test]
fn skinning_matches_smplx_vertices_and_joints() {
    let g = load_golden();
    let body = body();
    assert_eq!(body.num_vertices(), g.v, "golden and body model disagree on V");
    let mut verts = vec![Vec3::ZERO; g.v];
    let mut joints = [Vec3::ZERO; NUM_JOINTS];
    let (mut worst_v, mut worst_j) = (0.0f64, 0.0f64);
    for i in 0..g.n {
        let (betas, rots, transl) = params(&g, i);
        body.skin(&betas, &rots, transl, &mut verts, &mut joints).unwrap();
        for (j, p) in joints.iter().enumerate() {
            let d = dist(*p, &g.joints[(i * NUM_JOINTS + j) * 3..]);
            assert!(d <= TOL_M, "set {i} joint {j}: {d:e} m");
            worst_j = worst_j.max(d);
        }
        for (k, p) in verts.iter().enumerate() {
            let d = dist(*p, &g.vertices[(i * g.v + k) * 3..]);
            assert!(d <= TOL_M, "set {i} vertex {k}: {d:e} m");
            worst_v = worst_v.max(d);
        }
    }
    println!("skinning: {} sets x {} vertices, max vertex diff {worst_v:.3e} m, max joint diff {worst_j:.3e} m", g.n, g.v);
}

#[test]
fn parity_is_not_vacuous() {
    // The golden sets must actually pose and shape the body (not all rest poses).
    let g = load_golden();
    let posed = (0..g.n).filter(|&i| g.pose[i * NUM_JOINTS * 3..(i + 1) * NUM_JOINTS * 3].iter().any(|&x| x.abs() > 0.1)).count();
    let shaped = (0..g.n).filter(|&i| g.betas[i * NUM_BETAS..(i + 1) * NUM_BETAS].iter().any(|&x| x.abs() > 0.1)).count();
    assert!(posed >= 1 && shaped >= 1, "golden has {posed} posed and {shaped} shaped sets");
}

#[test]
fn shipped_decoder_blob_rejects_truncation_and_corruption() {
    let dec = JointDecoder::from_body(&body());
    let mut blob = vec![0u8; JointDecoder::BLOB_LEN];
    assert_eq!(dec.to_blob(&mut blob).unwrap(), JointDecoder::BLOB_LEN);
    assert_eq!(JointDecoder::from_blob(&blob).unwrap(), dec);
    for len in 0..blob.len() {
        assert!(JointDecoder::from_blob(&blob[..len]).is_err(), "length {len} accepted");
    }
    for at in 0..blob.len() {
        let mut bad = blob.clone();
        bad[at] ^= 0x10;
        assert!(JointDecoder::from_blob(&bad).is_err(), "flipped byte {at} accepted");
    }
}

#[test]
fn non_finite_params_are_rejected_by_name() {
    let body = body();
    let dec = JointDecoder::from_body(&body);
    let mut joints = [Vec3::ZERO; NUM_JOINTS];
    let mut verts = vec![Vec3::ZERO; body.num_vertices()];
    let mut betas = [0.0f32; NUM_BETAS];
    betas[4] = f32::NAN;
    let rots = [Mat3::IDENTITY; NUM_JOINTS];
    let e = dec.decode_joints(&betas, &rots, &mut joints).unwrap_err();
    assert!(e.to_string().contains("betas[4]"), "{e}");
    let e = body.skin(&betas, &rots, Vec3::ZERO, &mut verts, &mut joints).unwrap_err();
    assert!(e.to_string().contains("betas[4]"), "{e}");
    let mut rots = rots;
    rots[9] = Mat3::from_diagonal(Vec3::new(1.0, f32::INFINITY, 1.0));
    let e = dec.decode_joints(&[0.0; NUM_BETAS], &rots, &mut joints).unwrap_err();
    assert!(e.to_string().contains("rotations[9]"), "{e}");
}
