//! Throughput of `f2m synth`'s renderer (one core): a whole frame (pose, forward
//! kinematics, skinning, rasterising, ray casting the scene, sensor) and its parts.
//!
//! `cargo bench -p f2m-synth --bench synth` (needs `models/body/open_body.npz`).

use std::path::PathBuf;

use f2m_runtime::lens::file::parse_toml;
use f2m_runtime::smpl::{npz::Npz, BodyModel};
use glam::{Mat3, Vec3};
use f2m_synth::appearance::Split;
use f2m_synth::camera::{default_calibration_toml, OutFormat};
use f2m_synth::generator::{Config, Generator};
use f2m_synth::style::Style;

fn main() {
    divan::main();
}

fn body_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/body/open_body.npz")
}

fn setup(size: u32) -> (BodyModel, Vec<f64>, f2m_runtime::lens::Calibration) {
    let body = BodyModel::load(&body_path()).expect("models/body/open_body.npz");
    let weights = Npz::open(&body_path())
        .and_then(|mut z| z.f64("weights"))
        .expect("weights")
        .data;
    let calib = parse_toml(&default_calibration_toml(size, size), "<built-in>", None)
        .expect("built-in lens");
    (body, weights, calib)
}

/// One whole frame, 300 frames per clip (clip set-up amortised as in a real run).
#[divan::bench(args = [128, 256])]
fn frame(bencher: divan::Bencher, size: u32) {
    let (body, weights, calib) = setup(size);
    let cfg = Config {
        frames: 300,
        seed: 1,
        split: Split::Train,
        subjects: 1,
        first_subject: 0,
        fps: 30.0,
        format: OutFormat::Rgb24,
        style: Style::Train,
    };
    let mut gen = Generator::new(&body, &weights, &calib, cfg).expect("generator");
    gen.start_clip(0, 1_000_000).expect("clip");
    let mut f = 0u32;
    bencher.bench_local(|| {
        gen.render(f).expect("render");
        f += 1;
        divan::black_box(gen.payload().len())
    });
}

/// Linear blend skinning of the whole mesh (the runtime's `BodyModel::skin`).
#[divan::bench]
fn skin(bencher: divan::Bencher) {
    let (body, _, _) = setup(64);
    let mut verts = vec![Vec3::ZERO; body.num_vertices()];
    let mut joints = [Vec3::ZERO; 24];
    let mut rot = [Mat3::IDENTITY; 24];
    for (i, r) in rot.iter_mut().enumerate() {
        *r = Mat3::from_rotation_x(0.05 * i as f32) * Mat3::from_rotation_z(0.02 * i as f32);
    }
    let betas = [0.3f32; 10];
    bencher.bench_local(|| {
        body.skin(
            &betas,
            &rot,
            Vec3::new(0.0, 0.1, 0.5),
            &mut verts,
            &mut joints,
        )
        .expect("skin");
        divan::black_box(verts[0])
    });
}
