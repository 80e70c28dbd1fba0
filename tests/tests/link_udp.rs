//! The UDP transport on 127.0.0.1: delivery, latency on the shared clock, fault
//! injection over real datagrams, and a sender whose receiver is gone.

mod link_common;

use std::time::{Duration, Instant};

use f2m_runtime::clock::monotonic_now_ns;
use f2m_runtime::link::fault::{FaultConfig, FaultInjector};
use f2m_runtime::link::{
    Arrival, DecodeError, Message, UdpLink, UdpReceiver, UdpRecvError, UdpSendError, MAX_PACKET_LEN,
};
use link_common::{bytes_of, packets};

const WAIT: Option<Duration> = Some(Duration::from_secs(2));

#[test]
fn loopback_delivers_every_packet_with_latency() {
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let mut tx = UdpLink::connect(&rx.local_addr().to_string()).unwrap();
    let sent = packets(21, 0, 400, 0);
    for (i, template) in sent.iter().enumerate() {
        // Stamp with the real clock, as the headset does.
        let mut message = template.message;
        let now = monotonic_now_ns();
        if let Message::Pose(p) = &mut message {
            p.ts_capture_ns = now - 5_000_000;
        }
        let seq = tx.send(now, &message).unwrap();
        assert_eq!(seq, i as u32);
        // Paced: one in flight at a time, so the socket buffer never overflows.
        let got = rx.recv(WAIT).unwrap().unwrap();
        assert_eq!(got.repr.message, message);
        assert_eq!(got.repr.sequence, seq);
        assert_eq!(
            got.arrival,
            if i == 0 {
                Arrival::First
            } else {
                Arrival::InOrder
            }
        );
        if matches!(message, Message::Pose(_)) {
            let latency_ns = got.latency_ns.unwrap();
            assert!(
                (5_000_000..1_000_000_000).contains(&latency_ns),
                "{latency_ns}"
            );
        }
    }
    let stats = rx.stats();
    assert_eq!(
        (
            stats.received,
            stats.gaps,
            stats.corrupt,
            stats.latency.clock_mismatch
        ),
        (400, 0, 0, 0)
    );
    assert_eq!(
        stats.latency.count,
        sent.iter()
            .filter(|r| matches!(r.message, Message::Pose(_)))
            .count() as u64
    );
    assert_eq!(tx.stats().sent, 400);
    // Nothing more: a timeout is `None`, promptly.
    let t0 = Instant::now();
    assert!(rx.recv(Some(Duration::from_millis(50))).unwrap().is_none());
    assert!(t0.elapsed() < Duration::from_secs(1));
}

#[test]
fn injected_faults_over_real_datagrams() {
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let mut tx = UdpLink::connect(&rx.local_addr().to_string()).unwrap();
    let sent = packets(22, 1000, 1500, 0);
    let config = FaultConfig {
        drop: 0.05,
        flip: 0.08,
        duplicate: 0.04,
        reorder: 0.05,
        truncate: 0.05,
    };
    let delivered = FaultInjector::new(22, config).run(sent.iter().map(bytes_of));
    let mut corrupt = 0;
    for d in &delivered {
        tx.send_raw(0, &d.bytes).unwrap();
        match rx.recv(WAIT) {
            Ok(Some(a)) => {
                assert!(d.intact, "unit {} corrupted but accepted", d.unit);
                assert_eq!(a.repr, sent[d.unit]);
            }
            Err(UdpRecvError::Decode { len, .. }) => {
                assert!(!d.intact, "unit {} intact but rejected", d.unit);
                assert_eq!(len, d.bytes.len());
                corrupt += 1;
            }
            other => panic!("unit {}: {other:?}", d.unit),
        }
    }
    // An oversized datagram is rejected, not cut to size and accepted.
    let mut big = bytes_of(&sent[0]);
    big.resize(MAX_PACKET_LEN + 100, 0);
    tx.send_raw(0, &big).unwrap();
    assert!(matches!(
        rx.recv(WAIT),
        Err(UdpRecvError::Decode { source: DecodeError::Trailing { .. }, len, .. }) if len == MAX_PACKET_LEN + 1
    ));
    let stats = rx.stats();
    assert_eq!(stats.corrupt, corrupt + 1);
    assert!(
        corrupt > 100 && stats.gaps > 50 && stats.duplicates > 30 && stats.reordered > 30,
        "{stats:?}"
    );
}

#[test]
fn sender_without_receiver_never_blocks_or_panics() {
    // A port that was free a moment ago: nobody listens there.
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut tx = UdpLink::connect(&format!("127.0.0.1:{port}")).unwrap();
    let message = packets(23, 0, 1, 0)[0].message;
    let t0 = Instant::now();
    let mut refused = 0;
    for _ in 0..2000 {
        match tx.send(monotonic_now_ns(), &message) {
            Ok(_) => {}
            Err(UdpSendError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::ConnectionRefused =>
            {
                refused += 1
            }
            Err(UdpSendError::WouldBlock { .. }) => {}
            Err(e) => panic!("{e}"),
        }
    }
    let elapsed = t0.elapsed();
    assert!(
        elapsed < Duration::from_secs(2),
        "2000 sends took {elapsed:?}"
    );
    assert_eq!(tx.next_sequence(), 2000);
    let stats = tx.stats();
    assert_eq!(stats.sent + stats.dropped, 2000);
    // Linux reports the ICMP port-unreachable on later sends of a connected socket.
    #[cfg(target_os = "linux")]
    assert!(refused > 0 && stats.dropped == refused);
    // A value that must not go out is refused at the source.
    let mut bad = message;
    if let Message::Pose(p) = &mut bad {
        p.confidence = f32::NAN;
    }
    assert!(matches!(
        tx.send(0, &bad),
        Err(UdpSendError::Invalid { .. })
    ));
}

#[test]
fn bad_addresses_name_the_address() {
    let e = UdpLink::connect("not-an-address")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("`not-an-address`") && e.contains("host:port"),
        "{e}"
    );
    let taken = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let e = UdpReceiver::bind(&taken.local_addr().to_string())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains(&taken.local_addr().to_string()), "{e}");
}
