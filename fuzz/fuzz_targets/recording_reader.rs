//! Fuzz the recording reader: any bytes must open or fail with an error, and every
//! frame of whatever opens must read or fail with an error; never a panic, never an
//! allocation beyond the input's size.
//! Run: cargo +nightly fuzz run recording_reader (seed: corpus/recording_reader/seed-*).
#![no_main]

use std::io::Cursor;

use f2m_runtime::recording::{to_rgb8, Reader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(mut r) = Reader::from_reader(Cursor::new(data), "fuzz.f2mrec") else {
        return;
    };
    let _ = r.report().truncated_tail.map(|t| t.to_string());
    let mut buf = Vec::new();
    let mut rgb = Vec::new();
    for i in 0..r.frame_count().min(256) {
        let _ = r.read_meta(i);
        if let Ok(f) = r.read_frame(i, &mut buf) {
            assert_eq!(f.payload.len(), f.meta.payload_len as usize);
            // Bound the conversion buffer by what a payload can describe.
            let l = f.meta.layout;
            if l.rgb8_len() <= 1 << 22 {
                rgb.resize(l.rgb8_len(), 0);
                let _ = to_rgb8(&l, f.payload, &mut rgb);
            }
        }
    }
    let mut it = r.frames(true);
    let mut n = 0;
    while let Some(f) = it.next_frame() {
        let _ = f.map(|f| f.meta.index);
        n += 1;
        if n > 256 {
            break;
        }
    }
});
