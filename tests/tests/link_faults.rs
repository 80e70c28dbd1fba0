//! The link under a seeded lossy channel: thousands of packets through the
//! `FaultInjector`, as UDP-style datagrams and as one COBS byte stream. The receiver must
//! accept only packets equal to what was sent, reject and count every corrupted one, and
//! count gaps, duplicates and reordering exactly as the injector's own record predicts.

mod link_common;

use std::collections::{HashMap, HashSet};

use f2m_runtime::link::fault::{Delivered, Fault, FaultConfig, FaultInjector};
use f2m_runtime::link::{FrameDecoder, FramedWriter, LinkStats};
use link_common::{bytes_of, packets};

const NOISY: FaultConfig = FaultConfig {
    drop: 0.05,
    flip: 0.05,
    duplicate: 0.03,
    reorder: 0.05,
    truncate: 0.03,
};

/// What a correct receiver reports, computed from the sequence of sent indices it accepted
/// (in arrival order), with unbounded sets instead of a window.
#[derive(Debug, Default, PartialEq, Eq)]
struct Expected {
    received: u64,
    gaps: u64,
    reordered: u64,
    duplicates: u64,
    corrupt: u64,
}

fn expected_from(accepted: &[usize], corrupt: u64) -> Expected {
    let mut seen = HashSet::new();
    let mut expected = Expected {
        corrupt,
        ..Expected::default()
    };
    let (Some(&first), Some(&highest)) = (accepted.first(), accepted.iter().max()) else {
        return expected;
    };
    let mut max_so_far = first;
    for &index in accepted {
        if !seen.insert(index) {
            expected.duplicates += 1;
            continue;
        }
        expected.received += 1;
        if index < max_so_far {
            expected.reordered += 1;
        }
        max_so_far = max_so_far.max(index);
    }
    // Missing between the first packet seen and the highest.
    expected.gaps = (first..=highest).filter(|i| !seen.contains(i)).count() as u64;
    expected
}

fn observed(stats: &LinkStats) -> Expected {
    Expected {
        received: stats.received,
        gaps: stats.gaps,
        reordered: stats.reordered,
        duplicates: stats.duplicates,
        corrupt: stats.corrupt,
    }
}

fn datagrams_through_faults(seed: u64, first_sequence: u32, n: usize) {
    let sent = packets(seed, first_sequence, n, 5_000_000_000);
    let sent_bytes: Vec<Vec<u8>> = sent.iter().map(bytes_of).collect();
    let mut injector = FaultInjector::new(seed ^ 0x5eed, NOISY);
    let delivered = injector.run(&sent_bytes);

    let mut stats = LinkStats::new();
    let mut accepted = Vec::new();
    for (k, d) in delivered.iter().enumerate() {
        let now_ns = 6_000_000_000 + k as u64 * 1_000;
        match stats.ingest(&d.bytes, now_ns) {
            Ok(a) => {
                // Accepted only when intact, and then equal to what was sent.
                assert!(
                    d.intact,
                    "datagram {k} (unit {}) was corrupted but accepted",
                    d.unit
                );
                assert_eq!(a.repr, sent[d.unit], "datagram {k}");
                accepted.push(d.unit);
            }
            Err(e) => assert!(
                !d.intact,
                "datagram {k} (unit {}) was intact but rejected: {e}",
                d.unit
            ),
        }
    }

    let corrupted = delivered.iter().filter(|d| !d.intact).count() as u64;
    let expected = expected_from(&accepted, corrupted);
    assert_eq!(observed(&stats), expected);

    // The same numbers straight from the injector's log.
    let log = injector.log();
    let lost = |f: &Option<Fault>| {
        matches!(
            f,
            Some(Fault::Dropped | Fault::Flipped { .. } | Fault::Truncated { .. })
        )
    };
    let first = delivered.iter().find(|d| d.intact).map_or(0, |d| d.unit);
    let highest = delivered
        .iter()
        .filter(|d| d.intact)
        .map(|d| d.unit)
        .max()
        .unwrap_or(0);
    let gaps_from_log = log[first..=highest]
        .iter()
        .filter(|r| lost(&r.fault))
        .count() as u64;
    let duplicated = log
        .iter()
        .filter(|r| r.fault == Some(Fault::Duplicated))
        .count() as u64;
    let delivered_units = log.iter().filter(|r| !lost(&r.fault)).count() as u64;
    assert_eq!(stats.gaps, gaps_from_log);
    assert_eq!(stats.duplicates, duplicated);
    assert_eq!(stats.received, delivered_units);
    // A delayed unit arrives late exactly when the unit after it got through.
    let delayed = log
        .windows(2)
        .filter(|w| {
            w[0].fault == Some(Fault::Delayed)
                && matches!(w[1].fault, None | Some(Fault::Duplicated))
        })
        .count() as u64;
    assert_eq!(stats.reordered, delayed);
    // The run exercised every fault.
    assert!(
        gaps_from_log > 100 && duplicated > 50 && delayed > 100 && corrupted > 200,
        "{expected:?}"
    );
    // Latency was booked for every accepted pose (the fake clock runs ahead of capture).
    let poses = accepted
        .iter()
        .collect::<HashSet<_>>()
        .into_iter()
        .filter(|&&i| matches!(sent[i].message, f2m_runtime::link::Message::Pose(_)))
        .count() as u64;
    assert_eq!(stats.latency.count + stats.latency.clock_mismatch, poses);
}

#[test]
fn datagrams_from_zero() {
    datagrams_through_faults(1, 0, 6000);
}

#[test]
fn datagrams_across_sequence_wraparound() {
    datagrams_through_faults(2, u32::MAX - 3000, 6000);
}

fn stream_through_faults(seed: u64, first_sequence: u32, n: usize) {
    let sent = packets(seed, first_sequence, n, 5_000_000_000);
    // One unit per frame as the writer put it on the wire, through a sink that takes a
    // few bytes per write (short writes).
    let mut writer = FramedWriter::new(f2m_runtime::link::fault::TrickleSink::new(seed, 37));
    let frames: Vec<Vec<u8>> = sent
        .iter()
        .map(|repr| {
            let result = writer.send_repr(repr);
            assert!(result.is_ok(), "{result:?}");
            std::mem::take(&mut writer.inner_mut().data)
        })
        .collect();
    // The first frame carries the sync byte.
    assert_eq!(frames[0][0], 0);
    assert!(frames[1..]
        .iter()
        .all(|f| f[0] != 0 && f.last() == Some(&0)));

    let mut injector = FaultInjector::new(seed ^ 0xc0b5, NOISY);
    let delivered: Vec<Delivered> = injector.run(&frames);
    let stream: Vec<u8> = delivered
        .iter()
        .flat_map(|d| d.bytes.iter().copied())
        .collect();

    // The decoder, fed in random chunks.
    let mut decoder = FrameDecoder::new();
    let mut stats = LinkStats::new();
    let mut accepted = Vec::new();
    let index_of: HashMap<u32, usize> = sent
        .iter()
        .enumerate()
        .map(|(i, r)| (r.sequence, i))
        .collect();
    let mut rest = &stream[..];
    let mut k = 0u64;
    while !rest.is_empty() {
        let take = (1 + injector.rng().below(97)).min(rest.len());
        let (mut chunk, tail) = rest.split_at(take);
        rest = tail;
        while let Some(frame) = decoder.next_frame(&mut chunk) {
            k += 1;
            match frame {
                Ok(bytes) => {
                    if let Ok(a) = stats.ingest(bytes, 6_000_000_000 + k) {
                        let index = index_of[&a.repr.sequence];
                        // Byte for byte what was sent.
                        assert!(
                            bytes == bytes_of(&sent[index]),
                            "accepted packet {index} differs from the one sent"
                        );
                        accepted.push(index);
                    }
                }
                Err(_) => stats.record_corrupt(),
            }
        }
    }

    // The model: cut the stream at every 0x00; a piece is a packet exactly when it is the
    // COBS encoding of a sent packet, and every other non-empty piece is corrupt.
    let by_encoding: HashMap<&[u8], usize> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            (
                f.strip_prefix(&[0])
                    .unwrap_or(f)
                    .strip_suffix(&[0])
                    .unwrap_or(f),
                i,
            )
        })
        .collect();
    let mut model_accepted = Vec::new();
    let mut model_corrupt = 0u64;
    for piece in stream.split(|&b| b == 0).filter(|p| !p.is_empty()) {
        match by_encoding.get(piece) {
            Some(&i) => model_accepted.push(i),
            None => model_corrupt += 1,
        }
    }
    // A trailing piece without its delimiter is still inside the decoder, not counted.
    if stream.last() != Some(&0) {
        if let Some(last) = stream
            .split(|&b| b == 0)
            .next_back()
            .filter(|p| !p.is_empty())
        {
            match by_encoding.get(last) {
                Some(_) => {
                    model_accepted.pop();
                }
                None => model_corrupt -= 1,
            }
        }
    }
    assert_eq!(accepted, model_accepted);
    assert_eq!(observed(&stats), expected_from(&accepted, model_corrupt));

    // Against the injector's record: a unit it dropped, flipped or cut is never accepted,
    // and an intact frame right after an intact frame always is.
    let log = injector.log();
    let accepted_set: HashSet<usize> = accepted.iter().copied().collect();
    for r in log {
        if matches!(
            r.fault,
            Some(Fault::Dropped | Fault::Flipped { .. } | Fault::Truncated { .. })
        ) {
            assert!(
                !accepted_set.contains(&r.unit),
                "unit {} was {:?} but accepted",
                r.unit,
                r.fault
            );
        }
    }
    for pair in delivered.windows(2) {
        if pair[0].intact && pair[1].intact {
            assert!(
                accepted_set.contains(&pair[1].unit),
                "intact unit {} after an intact one was lost",
                pair[1].unit
            );
        }
    }
    let frame_stats = decoder.stats();
    assert_eq!(frame_stats.bytes, stream.len() as u64);
    assert!(frame_stats.malformed + frame_stats.overflows <= stats.corrupt);
    assert!(
        stats.gaps > 100 && stats.duplicates > 50 && stats.reordered > 100 && stats.corrupt > 200,
        "{:?}",
        observed(&stats)
    );
}

#[test]
fn cobs_stream_from_zero() {
    stream_through_faults(3, 0, 6000);
}

#[test]
fn cobs_stream_across_sequence_wraparound() {
    stream_through_faults(4, u32::MAX - 2500, 6000);
}

#[test]
fn clean_channel_loses_nothing() {
    let sent = packets(5, 100, 2000, 1);
    let mut injector = FaultInjector::new(5, FaultConfig::default());
    let mut stats = LinkStats::new();
    for d in injector.run(sent.iter().map(bytes_of)) {
        let accepted = stats.ingest(&d.bytes, 10);
        assert_eq!(accepted.map(|a| a.repr), Ok(sent[d.unit]));
    }
    assert_eq!(
        observed(&stats),
        Expected {
            received: 2000,
            ..Expected::default()
        }
    );
}
