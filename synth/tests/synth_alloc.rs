//! The renderer allocates nothing per frame: a counting global allocator watches
//! `Generator::render` after the clip has started.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use f2m_runtime::lens::file::parse_toml;
use f2m_runtime::smpl::{npz::Npz, BodyModel};
use f2m_synth::appearance::Split;
use f2m_synth::camera::{default_calibration_toml, OutFormat};
use f2m_synth::camera::Blur;
use f2m_synth::generator::{Config, Generator};
use f2m_synth::style::Style;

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
    // Enough clips that JPEG artefacts, each blur and a near occluder all occur.
    let (mut jpeg, mut motion, mut gauss, mut near) = (0, 0, 0, 0);
    for (format, style) in [
        (OutFormat::Rgb24, Style::Train),
        (OutFormat::Yuyv, Style::Heldout),
    ] {
        let subjects = 12;
        let cfg = Config {
            frames: subjects * 6,
            seed: 9,
            split: Split::Test,
            subjects,
            first_subject: 0,
            fps: 30.0,
            format,
            style,
        };
        let mut gen = Generator::new(&body, &weights, &calib, cfg).unwrap();
        for k in 0..subjects {
            let (_, n) = gen.clip_range(k);
            gen.start_clip(k, n).unwrap();
            let s = *gen.sensor().unwrap();
            jpeg += usize::from(s.jpeg_quality.is_some());
            motion += usize::from(matches!(s.blur, Blur::Motion { .. }));
            gauss += usize::from(matches!(s.blur, Blur::Gaussian { .. }));
            near += usize::from(gen.has_near_thing());
            gen.render(0).unwrap(); // first frame may size the scratch buffers
            let before = ALLOCS.load(Ordering::Relaxed);
            for f in 1..n {
                gen.render(f).unwrap();
            }
            let after = ALLOCS.load(Ordering::Relaxed);
            assert_eq!(
                after - before,
                0,
                "{} allocations in {} frames ({format:?}, {style:?}, clip {k})",
                after - before,
                n - 1
            );
            assert!(gen.payload().iter().any(|&b| b > 0));
        }
    }
    assert!(
        jpeg > 0 && motion > 0 && gauss > 0 && near > 0,
        "jpeg {jpeg}, motion blur {motion}, gaussian blur {gauss}, near things {near} of 24 clips"
    );
}
