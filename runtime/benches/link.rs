//! Per-packet cost of the joints link: a full pose packet (rotations, betas, in-view
//! mask; 752 bytes) emitted as plaintext, and sealed / opened by the secure envelope
//! (XChaCha20-Poly1305 + replay window, 796 bytes). `cargo bench -p f2m-runtime --bench link`.

use f2m_runtime::link::secure::{BootId, LinkKey, Opener, Sealer, MAX_SEALED_LEN};
use f2m_runtime::link::{Message, LinkPose, Repr, MAX_PACKET_LEN};

fn main() {
    divan::main();
}

fn pose() -> Repr {
    let mut joints = [[0.0f32; 3]; 24];
    for (i, j) in joints.iter_mut().enumerate() {
        *j = [i as f32 * 0.01, -0.5 + i as f32 * 0.02, 0.3];
    }
    Repr {
        sequence: 7,
        ts_emit_ns: 1_000_000,
        message: Message::Pose(LinkPose {
            ts_capture_ns: 990_000,
            confidence: 0.8,
            joints_in_head_m: joints,
            rotations: Some([[0.0, 0.0, 0.0, 1.0]; 24]),
            betas: Some([0.1; 10]),
            root_relative: false,
            in_view_mask: Some(0xff_ffff),
        }),
    }
}

const KEY: LinkKey = LinkKey { id: 1, key: [0x42; 32] };

#[divan::bench]
fn emit_plaintext(b: divan::Bencher) {
    let repr = pose();
    let mut buf = [0u8; MAX_PACKET_LEN];
    b.bench_local(|| divan::black_box(repr.write_to(&mut buf).len()));
}

#[divan::bench]
fn emit_and_seal(b: divan::Bencher) {
    let repr = pose();
    let mut buf = [0u8; MAX_PACKET_LEN];
    let mut out = [0u8; MAX_SEALED_LEN];
    let mut sealer = Sealer::new(&KEY, BootId::new(1, [2; 8]));
    b.bench_local(|| {
        let p = repr.write_to(&mut buf);
        divan::black_box(sealer.seal(p, &mut out).map(|s| s.len()).unwrap_or(0))
    });
}

#[divan::bench]
fn open_and_parse(b: divan::Bencher) {
    let repr = pose();
    let mut buf = [0u8; MAX_PACKET_LEN];
    let mut sealer = Sealer::new(&KEY, BootId::new(1, [2; 8]));
    // Distinct counters: each opened envelope is new to the window.
    let n = 1 << 16;
    let mut sealed = vec![[0u8; MAX_SEALED_LEN]; n];
    let mut len = 0;
    for s in sealed.iter_mut() {
        let p = repr.write_to(&mut buf);
        len = sealer.seal(p, s).unwrap().len();
    }
    let mut opener = Opener::new(&KEY);
    let mut plain = [0u8; MAX_PACKET_LEN];
    let mut i = 0usize;
    b.bench_local(|| {
        if i % n == 0 {
            opener = Opener::new(&KEY);
        }
        let s = &sealed[i % n][..len];
        i += 1;
        let ok = opener.open(s, &mut plain, 0).map(|o| Repr::from_bytes(o.packet).is_ok()).unwrap_or(false);
        divan::black_box(ok)
    });
}
