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
