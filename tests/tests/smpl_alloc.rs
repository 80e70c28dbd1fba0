//! The SMPL hot paths allocate nothing: a counting global allocator (per thread, so the
//! test harness's own threads do not disturb the count) watches 1000 calls each of
//! `JointDecoder::decode_joints`, `decode_joints_and_frames`, 6D decoding and
//! `BodyModel::skin` on the shipped body model, after setup.


use f2m_runtime::smpl::rotation::{axis_angle_to_mat3, rot6d_pose_to_mat3};
use f2m_runtime::smpl::{Affine3A, BodyModel, JointDecoder, Mat3, Vec3, NUM_JOINTS};

#[global_allocator]
static GLOBAL: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;

fn allocations() -> u64 {
    f2m_tests::alloc::this_thread()
}

#[test]
fn counter_sees_allocations() {
    // The instrument works: a Vec is counted.
    let before = allocations();
    let v: Vec<u8> = std::hint::black_box(Vec::with_capacity(64));
    drop(v);
    assert_eq!(allocations() - before, 1);
}

#[test]
fn decode_and_skin_allocate_nothing() {
    let body = BodyModel::load(&f2m_tests::models("body/open_body.npz")).unwrap();
    let dec = JointDecoder::from_body(&body);
    let mut verts = vec![Vec3::ZERO; body.num_vertices()];
    let mut joints = [Vec3::ZERO; NUM_JOINTS];
    let mut frames = [Affine3A::IDENTITY; NUM_JOINTS];
    let mut rots = [Mat3::IDENTITY; NUM_JOINTS];
    let mut six = [0.0f32; 6 * NUM_JOINTS];

    let before = allocations();
    for call in 0..1000u32 {
        let t = call as f32 * 1e-3;
        for (j, r) in rots.iter_mut().enumerate() {
            *r = axis_angle_to_mat3(Vec3::new(t, 0.1 * j as f32, -t)).unwrap();
        }
        for (j, chunk) in six.chunks_exact_mut(6).enumerate() {
            chunk.copy_from_slice(&[1.0, t, 0.0, -t, 1.0, 0.01 * j as f32]);
        }
        let betas = [t; 10];
        dec.decode_joints(&betas, &rots, &mut joints).unwrap();
        dec.decode_joints_and_frames(&betas, &rots, &mut joints, &mut frames).unwrap();
        rot6d_pose_to_mat3(&six, &mut rots).unwrap();
        body.skin(&betas, &rots, Vec3::new(0.0, t, 1.0), &mut verts, &mut joints).unwrap();
        // Error paths must not allocate either.
        assert!(dec.decode_joints(&[f32::NAN; 10], &rots, &mut joints).is_err());
    }
    let n = allocations() - before;
    assert_eq!(n, 0, "{n} allocations in 1000 decode + skin calls");
    std::hint::black_box((&verts, &joints, &frames));
}
