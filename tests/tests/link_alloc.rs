//! The link's per-packet path allocates nothing: emit, COBS framing, stream decoding,
//! parsing and book-keeping, UDP send and receive, plaintext and sealed. Counted with a global allocator.

mod link_common;

use std::time::Duration;

use f2m_runtime::link::{
    FrameDecoder, FramedWriter, LinkStats, UdpLink, UdpReceiver, MAX_FRAME_LEN, MAX_PACKET_LEN,
};

#[global_allocator]
static GLOBAL: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;

// One test in this binary, so no other test thread allocates while counting.
#[test]
fn per_packet_path_does_not_allocate() {
    let sent = link_common::packets(31, 0, 1200, 1_000);
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let mut tx = UdpLink::connect(&rx.local_addr().to_string()).unwrap();
    // The sealed link (XChaCha20-Poly1305, replay window) on a second pair.
    let key = f2m_runtime::link::LinkKey { id: 3, key: [0x42; 32] };
    let boot = f2m_runtime::link::BootId::new(1, [5; 8]);
    let mut srx = UdpReceiver::bind("127.0.0.1:0").unwrap().with_opener(f2m_runtime::link::Opener::new(&key));
    let mut stx = UdpLink::connect(&srx.local_addr().to_string())
        .unwrap()
        .with_sealer(f2m_runtime::link::Sealer::new(&key, boot));
    let mut decoder = FrameDecoder::new();
    let mut stream_stats = LinkStats::new();
    let mut packet = [0u8; MAX_PACKET_LEN];
    let mut wire = [0u8; MAX_FRAME_LEN];
    let timeout = Some(Duration::from_secs(2));

    let mut round = |repr: &f2m_runtime::link::Repr| -> usize {
        let len = repr.write_to(&mut packet).len();
        // Serial path: frame into a fixed slice, decode it back, book it.
        let mut writer = FramedWriter::new(&mut wire[..]);
        assert!(writer.send_repr(repr).is_ok());
        let written = MAX_FRAME_LEN - writer.into_inner().len();
        let mut input = &wire[..written];
        let mut frames = 0;
        while let Some(frame) = decoder.next_frame(&mut input) {
            let bytes = frame.unwrap_or(&[]);
            assert_eq!(bytes, &packet[..len]);
            assert!(stream_stats.ingest(bytes, 2_000_000_000).is_ok());
            frames += 1;
        }
        // UDP path, plaintext and sealed.
        assert!(tx.send_repr(repr).is_ok());
        assert!(matches!(rx.recv(timeout), Ok(Some(a)) if a.repr == *repr));
        assert!(stx.send_repr(repr).is_ok());
        assert!(matches!(srx.recv(timeout), Ok(Some(a)) if a.repr == *repr));
        frames
    };
    // Warm-up (first socket calls, lazy statics).
    for repr in &sent[..200] {
        assert_eq!(round(repr), 1);
    }
    // The counter does count.
    let probe = f2m_tests::alloc::all_threads();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(8)));
    assert_eq!(f2m_tests::alloc::all_threads(), probe + 1);

    let before = f2m_tests::alloc::all_threads();
    for repr in &sent[200..] {
        round(repr);
    }
    let allocations = f2m_tests::alloc::all_threads() - before;
    assert_eq!(allocations, 0, "{allocations} allocations for 1000 packets");
    assert_eq!(stream_stats.received, 1200);
    assert_eq!(rx.stats().received, 1200);
    assert_eq!(srx.secure_counts().map(|c| (c.accepted, c.dropped())), Some((1200, 0)));
}
