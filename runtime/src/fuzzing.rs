//! The bodies of the parser fuzz targets, shared by `fuzz/fuzz_targets/*` (cargo-fuzz,
//! nightly, coverage-guided) and by `tests/tests/parsers_mutate.rs` (a deterministic
//! mutation run of the same bodies on the stable toolchain, in every `cargo test`).
//! Each takes arbitrary bytes, must not panic, and asserts what must hold for input that
//! parses. Not an API.
#![doc(hidden)]

use crate::link::secure::{LinkKey, Opener, MAX_SEALED_LEN};
use crate::link::{Repr, MAX_PACKET_LEN};

/// A fixed key for the envelope target (the fuzzer must forge against it).
pub const FUZZ_KEY: LinkKey = LinkKey { id: 1, key: [0x42; 32] };

/// The sealed-link receiver and the key-file parser.
pub fn secure_open(data: &[u8]) {
    let mut opener = Opener::new(&FUZZ_KEY);
    let mut out = [0u8; MAX_PACKET_LEN];
    // The whole input as one datagram, then as a stream of length-prefixed datagrams.
    let _ = opener.open(data, &mut out, 0);
    let mut rest = data;
    let mut now = 0;
    while let Some((&n, tail)) = rest.split_first() {
        let n = (n as usize * 4).min(tail.len()).min(MAX_SEALED_LEN + 8);
        let (d, t) = tail.split_at(n);
        if let Ok(o) = opener.open(d, &mut out, now) {
            // Only authentic envelopes open; the fuzzer cannot forge one, so reaching
            // here with a random input is a bug.
            panic!("a fuzzed envelope opened: counter {}", o.counter);
        }
        now += 1_000_000;
        rest = t;
    }
    let c = *opener.counts();
    assert_eq!(c.accepted, 0);
    if let Ok(text) = core::str::from_utf8(data) {
        if let Ok(k) = LinkKey::parse(text) {
            let mut s = String::new();
            k.write_text(&mut s).unwrap();
            let back = LinkKey::parse(&s).expect("a written key parses");
            assert_eq!((back.id, back.key), (k.id, k.key));
        }
    }
}

/// The table container (remap and EPE tables from flash or a file).
pub fn table(data: &[u8]) {
    if let Ok(t) = crate::table::Table::parse(data) {
        assert!(t.payload().len() <= data.len());
        let _ = t.as_remap_entries();
    }
}

/// Calibration files: TOML, OpenCV YAML, OCamCalib, each as the text it is given.
pub fn calibration(data: &[u8]) {
    let Ok(text) = core::str::from_utf8(data) else { return };
    let _ = crate::lens::file::parse_toml(text, "fuzz.toml", None);
    let _ = crate::lens::file::opencv_lens(text, "fuzz.yaml", None);
    let _ = crate::lens::file::ocam_lens(text, "calib_results.txt", None);
}

/// The joint decoder's flash blob.
pub fn decoder_blob(data: &[u8]) {
    if let Ok(d) = crate::smpl::JointDecoder::from_blob(data) {
        let _ = format!("{:p}", &d);
    }
}

/// A joints packet (the plaintext link), parse then re-emit.
pub fn packet(data: &[u8]) {
    if let Ok(repr) = Repr::from_bytes(data) {
        let mut buf = [0u8; MAX_PACKET_LEN];
        assert_eq!(repr.write_to(&mut buf), data, "parse then emit changed the bytes");
    }
}

/// A body model archive (`.npz`, SMPL layout) from bytes, through the whole loader
/// (every array's declared shape is checked before its data is read).
pub fn npz(data: &[u8]) {
    let path = std::path::Path::new("fuzz.npz");
    if let Ok(npz) = crate::smpl::npz::Npz::from_reader(path, std::io::Cursor::new(data)) {
        if let Ok(body) = crate::smpl::BodyModel::from_npz(npz) {
            assert!(body.num_vertices() >= 1);
        }
    }
}

/// The daemon's configuration file, then the values the daemon parses out of it.
pub fn config(data: &[u8]) {
    let Ok(text) = core::str::from_utf8(data) else { return };
    if let Ok(c) = crate::config_file::FileConfig::parse(text, "fuzz.toml") {
        if let Some(t) = c.vrchat.as_ref().and_then(|v| v.trackers.as_deref()) {
            let _ = crate::link::avatar::TrackerMap::parse(t);
        }
    }
}

/// A `gt.jsonl` line (ground truth beside imported frames).
pub fn gt_json(data: &[u8]) {
    let Ok(text) = core::str::from_utf8(data) else { return };
    for (i, line) in text.lines().enumerate() {
        if let Ok(crate::recording::gt_json::GtLine { gt: Some(g), .. }) =
            crate::recording::gt_json::parse_gt_line(line, &format!("fuzz line {}", i + 1), 640, 480)
        {
            // Without an explicit mask, `visible` is a subset of `in_image`.
            if !line.contains("\"visible\"") {
                assert_eq!(g.visible & !g.in_image, 0);
            }
        }
    }
}

/// An image file imported as a recording frame, then converted as replay would.
pub fn image_import(data: &[u8]) {
    if let Ok((layout, payload)) = crate::recording::import::image_frame(data, "fuzz.img") {
        assert!(layout.width_px >= 1 && layout.width_px <= crate::recording::wire::MAX_FRAME_SIDE_PX);
        // Conversion allocates from the (checked) layout only; keep the fuzzer's
        // memory small by converting frames up to 1024 x 1024.
        if layout.rgb8_len() <= 1024 * 1024 * 3 {
            let mut out = vec![0u8; layout.rgb8_len()];
            let _ = crate::frame::to_rgb8(&layout, &payload, &mut out);
        }
    }
}

/// A recording: any bytes must open or fail with an error, and every frame of whatever
/// opens must read or fail with an error; never a panic, never an allocation beyond the
/// input's size.
pub fn recording_reader(data: &[u8]) {
    use crate::recording::{to_rgb8, Reader};
    let Ok(mut r) = Reader::from_reader(std::io::Cursor::new(data), "fuzz.f2mrec") else {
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
}
