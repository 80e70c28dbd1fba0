//! One Euro filter cost per pose (divan): 24 joints, and 24 joints + 24 rotations, the
//! work the daemon does per frame before an OSC link.
//!
//! `cargo bench -p f2m-runtime --bench filter`.

use divan::black_box;
use f2m_runtime::filter::{FilterParams, PoseFilter};
use glam::{EulerRot, Quat};

fn main() {
    divan::main();
}

const FRAME_NS: u64 = 33_333_333;

fn sample(i: u64) -> ([[f32; 3]; 24], [[f32; 4]; 24]) {
    let t = i as f32 * 0.033;
    let joints = core::array::from_fn(|j| {
        let s = j as f32;
        [0.1 * (t + s).sin(), -0.5 + 0.02 * (3.0 * t).cos(), 0.3 + 0.01 * s]
    });
    let rotations = core::array::from_fn(|j| {
        let s = j as f32;
        Quat::from_euler(EulerRot::XYZ, 0.3 * (t + s).sin(), 0.2 * t.cos(), 0.1 * s).to_array()
    });
    (joints, rotations)
}

#[divan::bench]
fn joints_only(bencher: divan::Bencher) {
    let mut f = PoseFilter::new(FilterParams::DEFAULT).unwrap();
    let samples: Vec<_> = (0..64).map(sample).collect();
    let mut i = 0u64;
    bencher.bench_local(|| {
        let (mut j, _) = samples[(i % 64) as usize];
        f.apply(i * FRAME_NS, &mut j, None);
        i += 1;
        black_box(j);
    });
}

#[divan::bench]
fn joints_and_rotations(bencher: divan::Bencher) {
    let mut f = PoseFilter::new(FilterParams::DEFAULT).unwrap();
    let samples: Vec<_> = (0..64).map(sample).collect();
    let mut i = 0u64;
    bencher.bench_local(|| {
        let (mut j, mut r) = samples[(i % 64) as usize];
        f.apply(i * FRAME_NS, &mut j, Some(&mut r));
        i += 1;
        black_box((j, r));
    });
}
