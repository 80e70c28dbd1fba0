//! Shared by the `link_*` tests: a deterministic stream of packets like the headset's.
#![allow(dead_code)]

use f2m_runtime::link::fault::XorShift64;
use f2m_runtime::link::{
    Heartbeat, Message, LinkPose, Repr, Status, TrackingState, BETA_COUNT, NUM_JOINTS, MAX_PACKET_LEN,
};

fn uniform(rng: &mut XorShift64, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.unit() as f32
}

/// `n` packets with consecutive sequence numbers from `first_sequence` (wrapping): poses
/// with random joints and random optional fields, a heartbeat every 30th, a status every
/// 100th. Timestamps advance 33.3 ms per packet from `t0_ns`.
pub fn packets(seed: u64, first_sequence: u32, n: usize, t0_ns: u64) -> Vec<Repr> {
    let mut rng = XorShift64::new(seed);
    (0..n)
        .map(|i| {
            let sequence = first_sequence.wrapping_add(i as u32);
            let ts_capture_ns = t0_ns + i as u64 * 33_333_333;
            let ts_emit_ns = ts_capture_ns + 8_000_000 + rng.below(4_000_000) as u64;
            let message = if i % 100 == 99 {
                Message::Status(Status {
                    state: [
                        TrackingState::Tracking,
                        TrackingState::NoCamera,
                        TrackingState::Error,
                    ][rng.below(3)],
                    code: rng.below(40) as u16,
                    frames_captured: i as u32,
                    dropped_stale: rng.below(50) as u32,
                    dropped_corrupt: rng.below(5) as u32,
                    camera_reopens: rng.below(3) as u32,
                })
            } else if i % 30 == 29 {
                Message::Heartbeat(Heartbeat {
                    frames_captured: i as u32,
                    frames_dropped: rng.below(10) as u32,
                    uptime_ns: ts_emit_ns,
                })
            } else {
                let mut joints_in_head_m = [[0.0; 3]; NUM_JOINTS];
                for c in joints_in_head_m.iter_mut().flatten() {
                    *c = uniform(&mut rng, -1.0, 1.5);
                }
                let rotations = (rng.below(2) == 1).then(|| {
                    let mut rotations = [[0.0; 4]; NUM_JOINTS];
                    for q in rotations.iter_mut() {
                        let v = [0; 4].map(|_| uniform(&mut rng, -1.0, 1.0));
                        let norm = v.iter().map(|c| c * c).sum::<f32>().sqrt().max(1e-3);
                        *q = v.map(|c| c / norm);
                    }
                    rotations
                });
                let betas = (rng.below(3) == 0)
                    .then(|| [0; BETA_COUNT].map(|_| uniform(&mut rng, -3.0, 3.0)));
                Message::Pose(LinkPose {
                    ts_capture_ns,
                    confidence: uniform(&mut rng, 0.0, 1.0),
                    joints_in_head_m,
                    rotations,
                    betas,
                    root_relative: false,
                    in_view_mask: (rng.below(2) == 0).then(|| rng.below(1 << 24) as u32),
                })
            };
            Repr {
                sequence,
                ts_emit_ns,
                message,
            }
        })
        .collect()
}

/// The packet bytes of `repr`.
pub fn bytes_of(repr: &Repr) -> Vec<u8> {
    let mut buf = [0u8; MAX_PACKET_LEN];
    repr.write_to(&mut buf).to_vec()
}
