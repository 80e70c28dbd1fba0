//! Attacks on the sealed joints link over 127.0.0.1 (`PROTOCOL.md`, "Secure envelope"),
//! each with its outcome asserted: a pre-start flood of forged packets (plaintext with a
//! valid CRC, and envelopes under another key), replays of every genuine packet, single
//! bit flips, a counter jump to 0x7fffffff and u64::MAX, a pose with joints at 1000 m
//! under a guessed key, an older session's recorded traffic under the real key, and a
//! sender restart. No forged or replayed packet is accepted, no genuine one is lost,
//! every drop is counted by reason, and the receiver's sequence statistics stay clean.

mod link_common;

use std::net::UdpSocket;
use std::time::Duration;

use f2m_runtime::link::secure::{BootId, DropCounts, LinkKey, Opener, Sealer, MAX_SEALED_LEN};
use f2m_runtime::link::{
    Message, LinkPose, Repr, UdpLink, UdpReceiver, UdpRecvError, MAX_PACKET_LEN,
};

const WAIT: Option<Duration> = Some(Duration::from_millis(500));

fn key(id: u8, fill: u8) -> LinkKey {
    let mut k = [0u8; 32];
    for (i, b) in k.iter_mut().enumerate() {
        *b = fill ^ (i as u8).wrapping_mul(29);
    }
    LinkKey { id, key: k }
}

fn sealed(sealer: &mut Sealer, repr: &Repr) -> Vec<u8> {
    let mut p = [0u8; MAX_PACKET_LEN];
    let plain = repr.write_to(&mut p);
    let mut out = [0u8; MAX_SEALED_LEN];
    sealer.seal(plain, &mut out).unwrap().to_vec()
}

/// Receives until `n` datagrams were handled (accepted or refused) or nothing comes.
fn pump(rx: &mut UdpReceiver, n: usize, accepted: &mut Vec<Repr>) {
    for _ in 0..n {
        match rx.recv(WAIT) {
            Ok(Some(a)) => accepted.push(a.repr),
            Ok(None) => break,
            Err(UdpRecvError::Rejected { .. }) | Err(UdpRecvError::Decode { .. }) => {}
            Err(e) => panic!("{e}"),
        }
    }
}

#[test]
fn no_forged_or_replayed_pose_is_accepted_and_no_genuine_one_lost() {
    let k = key(1, 0x5a);
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap().with_opener(Opener::new(&k));
    let addr = rx.local_addr();
    let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();
    attacker.connect(addr).unwrap();
    let mut accepted = Vec::new();

    // 1. Before the daemon starts: 300 plaintext poses with a valid CRC and sequence
    //    numbers 0..299, and 300 envelopes sealed under a guessed key with the right key
    //    id (counters 0..299).
    let forged = link_common::packets(7, 0, 300, 0);
    for r in &forged {
        attacker.send(&link_common::bytes_of(r)).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    let mut guessed = Sealer::new(&key(1, 0x11), BootId::new(u64::MAX / 2, [9; 8]));
    for r in &forged {
        attacker.send(&sealed(&mut guessed, r)).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    assert!(accepted.is_empty(), "a forged packet was accepted");
    let c = *rx.secure_counts().unwrap();
    assert_eq!((c.plaintext, c.forged, c.accepted), (300, 300, 0));

    // 2. The genuine sender: 20 poses, a heartbeat, a status (mixed kinds from the
    //    shared generator), through the daemon's own UdpLink with a sealer; a tap
    //    records the datagrams for the replays below.
    let tap = UdpSocket::bind("127.0.0.1:0").unwrap();
    tap.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let boot = BootId::new(1_000_000_000_000, [1, 2, 3, 4, 5, 6, 7, 8]);
    let mut daemon = UdpLink::connect(&tap.local_addr().unwrap().to_string())
        .unwrap()
        .with_sealer(Sealer::new(&k, boot));
    let genuine = link_common::packets(11, 0, 22, 1_000);
    let mut captured = Vec::new();
    let relay = UdpSocket::bind("127.0.0.1:0").unwrap();
    relay.connect(addr).unwrap();
    let mut buf = [0u8; 2048];
    for r in &genuine {
        daemon.send(r.ts_emit_ns, &r.message).unwrap();
        let n = tap.recv(&mut buf).unwrap();
        captured.push(buf[..n].to_vec());
        relay.send(&buf[..n]).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    assert_eq!(accepted.len(), genuine.len(), "a genuine packet was lost");
    for (got, sent) in accepted.iter().zip(&genuine) {
        assert_eq!(got.message, sent.message);
    }

    // 3. Every genuine datagram replayed.
    for d in &captured {
        attacker.send(d).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    // 4. One bit flipped in each, at spread positions (header, ciphertext, tag).
    for (i, d) in captured.iter().enumerate() {
        let mut t = d.clone();
        let pos = (i * 37 + 5) % t.len();
        t[pos] ^= 1 << (i % 8);
        attacker.send(&t).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    // 5. Counter jumps with the live boot id (what wrecked the statistics before).
    for counter in [0x7fff_ffffu64, u64::MAX - 1] {
        let mut t = captured[0].clone();
        t[20..28].copy_from_slice(&counter.to_le_bytes());
        attacker.send(&t).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    // 6. A pose with joints at 1000 m under the guessed key.
    let mut far = genuine.iter().find(|r| matches!(r.message, Message::Pose(_))).copied().unwrap();
    if let Message::Pose(p) = &mut far.message {
        p.joints_in_head_m = [[1000.0; 3]; 24];
    }
    attacker.send(&sealed(&mut guessed, &far)).unwrap();
    pump(&mut rx, 1, &mut accepted);
    // 7. An older session's traffic under the real key (recorded earlier): refused while
    //    the live session talks.
    let mut older = Sealer::new(&k, BootId::new(1_000, [7; 8]));
    for r in link_common::packets(13, 0, 5, 0) {
        attacker.send(&sealed(&mut older, &r)).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    assert_eq!(accepted.len(), genuine.len(), "an attack packet was accepted");

    // 8. The genuine sender goes on: nothing above moved the window.
    let more = link_common::packets(17, 22, 10, 2_000);
    for r in &more {
        daemon.send(r.ts_emit_ns, &r.message).unwrap();
        let n = tap.recv(&mut buf).unwrap();
        relay.send(&buf[..n]).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    assert_eq!(accepted.len(), genuine.len() + more.len(), "genuine packets after the attacks");

    // 9. The daemon restarts (a later boot, sequence from 0): accepted as a new session,
    //    and the old boot's packets are retired.
    let mut restarted = Sealer::new(&k, BootId::new(2_000_000_000_000, [4; 8]));
    for r in link_common::packets(19, 0, 5, 3_000) {
        relay.send(&sealed(&mut restarted, &r)).unwrap();
        pump(&mut rx, 1, &mut accepted);
    }
    attacker.send(&captured[3]).unwrap();
    pump(&mut rx, 1, &mut accepted);
    assert_eq!(accepted.len(), genuine.len() + more.len() + 5);

    let c: DropCounts = *rx.secure_counts().unwrap();
    eprintln!("{c:?}");
    assert_eq!(c.accepted, 37);
    assert_eq!(c.boots, 2);
    // The 22 replays are replays; a flipped bit lands in the magic or version
    // (malformed, or "FE" -> "FM": plaintext), the key id (unknown key), the counter (a
    // replay or too old) or anywhere else (forged). Each refusal is counted once.
    assert!(c.plaintext >= 300 && c.replayed >= 22, "{c:?}");
    assert_eq!(c.stale_boot, 5, "the older session while the live one talks");
    assert_eq!(c.retired_boot, 1, "the replay after the restart");
    assert_eq!(c.dropped(), 300 + 300 + 22 + 22 + 2 + 1 + 5 + 1, "{c:?}");

    let st = rx.stats();
    assert_eq!((st.received, st.gaps, st.duplicates), (37, 0, 0), "{st:?}");
    assert_eq!(st.restarts, 1, "the restart came from the authenticated boot id");
    let poses = accepted.iter().filter(|r| matches!(r.message, Message::Pose(LinkPose { .. }))).count();
    assert!(poses >= 20, "poses accepted: {poses}");
}
