//! The renderer allocates nothing per frame: a counting global allocator watches
//! `Generator::render` after the clip has started.

#![allow(dead_code)]

#[path = "../src/synth/mod.rs"]
mod synth;

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use f2m_runtime::lens::file::parse_toml;
use f2m_runtime::smpl::{npz::Npz, BodyModel};
use synth::appearance::Split;
use synth::camera::{default_calibration_toml, OutFormat};
use synth::generator::{Config, Generator};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn render_allocates_nothing_per_frame() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/body/open_body.npz");
    let body = BodyModel::load(&path).unwrap();
    let weights = Npz::open(&path).unwrap().f64("weights").unwrap().data;
    let calib = parse_toml(&default_calibration_toml(128, 128), "<built-in>", None).unwrap();
    for format in [OutFormat::Rgb24, OutFormat::Yuyv] {
        let cfg = Config { frames: 40, seed: 9, split: Split::Test, subjects: 2, first_subject: 0, fps: 30.0, format };
        let mut gen = Generator::new(&body, &weights, &calib, cfg).unwrap();
        for k in 0..2 {
            let (_, n) = gen.clip_range(k);
            gen.start_clip(k, n).unwrap();
            gen.render(0).unwrap(); // first frame may size the scratch buffers
            let before = ALLOCS.load(Ordering::Relaxed);
            for f in 1..n {
                gen.render(f).unwrap();
            }
            let after = ALLOCS.load(Ordering::Relaxed);
            assert_eq!(after - before, 0, "{} allocations in {} frames ({format:?})", after - before, n - 1);
            assert!(gen.payload().iter().any(|&b| b > 0));
        }
    }
}
