//! SMPL benchmarks (divan): the joint decoder, 6D decoding and full-mesh skinning.
//!
//! `cargo bench -p f2m-runtime --bench smpl`. The skinning bench uses the shipped body
//! model `models/body/open_body.npz` (override with `F2M_BODY_NPZ=<file>`).

use std::path::PathBuf;

use divan::black_box;
use f2m_runtime::smpl::rotation::{axis_angle_to_mat3, rot6d_pose_to_mat3};
use f2m_runtime::smpl::{BodyModel, JointDecoder, NUM_JOINTS};
use glam::{Affine3A, Mat3, Vec3};

fn main() {
    divan::main();
}

fn body_path() -> PathBuf {
    std::env::var_os("F2M_BODY_NPZ").map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/body/open_body.npz")
    })
}

fn load_body() -> BodyModel {
    let path = body_path();
    BodyModel::load(&path).unwrap_or_else(|e| panic!("bench needs a body model: {e}"))
}

fn pose() -> ([f32; 10], [Mat3; NUM_JOINTS]) {
    let betas = [0.5, -1.0, 0.3, 1.2, -0.4, 0.0, 0.8, -0.6, 0.2, 1.0];
    let rots = core::array::from_fn(|j| {
        let t = j as f32;
        axis_angle_to_mat3(Vec3::new(0.3 * t.sin(), 0.4 * (0.7 * t).cos(), 0.1 * t.cos())).unwrap()
    });
    (betas, rots)
}

#[divan::bench]
fn decode_joints(bencher: divan::Bencher) {
    let dec = JointDecoder::from_body(&load_body());
    let (betas, rots) = pose();
    let mut out = [Vec3::ZERO; NUM_JOINTS];
    bencher.bench_local(|| {
        dec.decode_joints(black_box(&betas), black_box(&rots), &mut out).unwrap();
        black_box(&out);
    });
}

#[divan::bench]
fn decode_joints_and_frames(bencher: divan::Bencher) {
    let dec = JointDecoder::from_body(&load_body());
    let (betas, rots) = pose();
    let mut out = [Vec3::ZERO; NUM_JOINTS];
    let mut frames = [Affine3A::IDENTITY; NUM_JOINTS];
    bencher.bench_local(|| {
        dec.decode_joints_and_frames(black_box(&betas), black_box(&rots), &mut out, &mut frames).unwrap();
        black_box((&out, &frames));
    });
}

#[divan::bench]
fn rot6d_pose_to_matrices(bencher: divan::Bencher) {
    let six: [f32; 144] = core::array::from_fn(|i| ((i as f32) * 0.37).sin());
    let mut out = [Mat3::IDENTITY; NUM_JOINTS];
    bencher.bench_local(|| {
        rot6d_pose_to_mat3(black_box(&six), &mut out).unwrap();
        black_box(&out);
    });
}

#[divan::bench]
fn blob_load(bencher: divan::Bencher) {
    let dec = JointDecoder::from_body(&load_body());
    let mut blob = [0u8; JointDecoder::BLOB_LEN];
    dec.to_blob(&mut blob).unwrap();
    bencher.bench_local(|| black_box(JointDecoder::from_blob(black_box(&blob)).unwrap()));
}

#[divan::bench]
fn skin_full_mesh(bencher: divan::Bencher) {
    let body = load_body();
    let (betas, rots) = pose();
    let mut verts = vec![Vec3::ZERO; body.num_vertices()];
    let mut joints = [Vec3::ZERO; NUM_JOINTS];
    bencher.counter(divan::counter::ItemsCount::new(body.num_vertices())).bench_local(|| {
        body.skin(black_box(&betas), black_box(&rots), Vec3::new(0.0, 0.1, 1.0), &mut verts, &mut joints).unwrap();
        black_box((&verts, &joints));
    });
}
