//! Fuzz the link decoders with arbitrary bytes, as one datagram and as a serial byte
//! stream: nothing may panic, what parses must re-emit to exactly the same bytes (the
//! encoding is canonical), and the receiver's counters must stay consistent.
//! Seeds: fuzz/corpus/link_decode/seed-* (from tests/peers/link/golden_packets.py).
#![no_main]

use f2m_runtime::link::framing::MAX_ENCODED_LEN;
use f2m_runtime::link::{FrameDecoder, LinkStats, Packet, Repr, JOINT_COUNT, MAX_PACKET_LEN};
use libfuzzer_sys::fuzz_target;

fn check_canonical(bytes: &[u8], repr: &Repr) {
    let mut buf = [0u8; MAX_PACKET_LEN];
    assert_eq!(
        repr.write_to(&mut buf),
        bytes,
        "parse then emit changed the bytes"
    );
    assert_eq!(repr.check_values(), Ok(()));
}

fuzz_target!(|data: &[u8]| {
    // One datagram.
    if let Ok(repr) = Repr::from_bytes(data) {
        check_canonical(data, &repr);
    }
    // Every accessor of an unchecked view, in and out of range.
    let packet = Packet::new_unchecked(data);
    let _ = (
        packet.magic(),
        packet.version(),
        packet.kind(),
        packet.flags(),
        packet.length(),
    );
    let _ = (
        packet.sequence(),
        packet.ts_emit_ns(),
        packet.ts_capture_ns(),
        packet.confidence(),
    );
    let _ = (
        packet.frames_captured(),
        packet.frames_dropped(),
        packet.uptime_ns(),
        packet.code(),
    );
    let _ = (
        packet.dropped_stale(),
        packet.dropped_corrupt(),
        packet.camera_reopens(),
        packet.state_raw(),
    );
    for i in 0..JOINT_COUNT + 2 {
        let _ = (
            packet.joint_in_head_m(i),
            packet.rotation(i),
            packet.beta(i),
        );
    }
    let _ = packet.check_crc();

    // A byte stream, in chunks whose size the input picks.
    let chunk = 1 + data.first().map_or(0, |&b| usize::from(b % 64));
    let mut decoder = FrameDecoder::new();
    let mut stats = LinkStats::new();
    let mut frames = 0u64;
    let mut failed = 0u64;
    for mut piece in data.chunks(chunk) {
        while let Some(frame) = decoder.next_frame(&mut piece) {
            match frame {
                Ok(bytes) => {
                    frames += 1;
                    assert!(bytes.len() <= MAX_ENCODED_LEN);
                    match stats.ingest(bytes, 1_000_000) {
                        Ok(accepted) => check_canonical(bytes, &accepted.repr),
                        Err(_) => failed += 1,
                    }
                }
                Err(_) => {
                    failed += 1;
                    stats.record_corrupt();
                }
            }
        }
    }
    let fs = decoder.stats();
    assert_eq!(fs.bytes, data.len() as u64);
    assert_eq!(fs.frames, frames);
    assert_eq!(
        stats.received + stats.duplicates + stats.corrupt,
        frames + fs.overflows + fs.malformed
    );
    assert_eq!(stats.corrupt + stats.unknown_kind, failed);
    assert!(stats.reordered + stats.restarts < stats.received.max(1));

    // Sequence book-keeping on arbitrary numbers: no overflow, no panic.
    let mut seq_stats = LinkStats::new();
    for word in data.chunks_exact(4) {
        seq_stats.on_sequence(u32::from_le_bytes([word[0], word[1], word[2], word[3]]));
    }
    assert!(seq_stats.received + seq_stats.duplicates == (data.len() / 4) as u64);
});
