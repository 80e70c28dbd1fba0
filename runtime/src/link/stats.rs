//! Receiver-side book-keeping: what arrived, what is missing, what was broken.
//!
//! Contract (`PROTOCOL.md`, "Sequence" and "Clocks"): a sender numbers every packet it
//! sends, of any kind, with one wrapping `u32` counter. From those numbers [`LinkStats`]
//! counts, with serial-number arithmetic (so wraparound at `u32::MAX` is seamless):
//!
//! - `gaps`: sequence numbers between the first packet seen and the highest seen that
//!   have not arrived. A number is counted missing when a later one arrives and is taken
//!   back when it arrives late, so at any time `gaps` is the number still missing (and
//!   numbers lost after the highest one seen are not yet counted).
//! - `reordered`: packets that arrived after a higher number (late, not lost). A packet
//!   older than the first one seen, within the window, is reordered too (it was never
//!   counted as a gap).
//! - `duplicates`: a number seen again within the last [`WINDOW`] numbers.
//! - `restarts`: a number more than [`WINDOW`] behind the highest: the sender restarted
//!   (its counter starts at 0 again); the window starts over from it, nothing is counted
//!   as a gap.
//! - `corrupt`: frames or packets that failed to decode (COBS, length, CRC, values).
//! - `unknown_kind`: CRC-valid packets of a kind this version does not know (a newer
//!   sender); their sequence numbers count as arrived.
//!
//! Latency is `now_ns - ts_capture_ns` for poses, which is only meaningful when the
//! receiver reads the same `CLOCK_MONOTONIC` as the sender (same host, or a loopback
//! test); a negative value is counted in `clock_mismatch` instead. `ts_emit_ns -
//! ts_capture_ns` (the sender's own pipeline latency) is valid on any host.
//!
//! Everything is fixed-size (a 1024-bit window); `no_std`, no allocation.

use super::wire::{DecodeError, Message, Packet, Repr};

/// How many sequence numbers back duplicates and late packets are recognised.
pub const WINDOW: u32 = 1024;
const WINDOW_WORDS: usize = (WINDOW / 64) as usize;
const _: () = assert!(WINDOW_WORDS * 64 == WINDOW as usize);

/// How one packet's sequence number relates to those before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// The first packet since start (or since `reset`).
    First,
    /// The next number after the highest.
    InOrder,
    /// Ahead of the highest by more than one: `missing` numbers skipped (counted as gaps).
    Gap { missing: u32 },
    /// Late: behind the highest, not seen before.
    Reordered,
    /// Seen before.
    Duplicate,
    /// Far behind the highest: the sender restarted.
    Restart,
}

/// Latency summary in nanoseconds (percentiles are the caller's: e.g. a histogram fed
/// from [`Accepted::latency_ns`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LatencyStats {
    pub count: u64,
    pub min_ns: u64,
    pub max_ns: u64,
    pub sum_ns: u64,
    /// Poses whose capture time lies after the receiver's now: the clocks differ.
    pub clock_mismatch: u64,
}

impl LatencyStats {
    pub fn mean_ns(&self) -> Option<u64> {
        self.sum_ns.checked_div(self.count)
    }
    fn record(&mut self, latency_ns: u64) {
        self.min_ns = if self.count == 0 {
            latency_ns
        } else {
            self.min_ns.min(latency_ns)
        };
        self.max_ns = self.max_ns.max(latency_ns);
        self.sum_ns = self.sum_ns.saturating_add(latency_ns);
        self.count += 1;
    }
}

/// A packet that passed [`LinkStats::ingest`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accepted {
    pub repr: Repr,
    pub arrival: Arrival,
    /// `now_ns - ts_capture_ns` for a pose that is not a duplicate, when not negative.
    pub latency_ns: Option<u64>,
}

/// Counters of one receiver. See the module docs for what each one means.
#[derive(Debug, Clone)]
pub struct LinkStats {
    /// Intact packets with a sequence number not seen before (duplicates excluded;
    /// packets of an unknown kind included, they are also in `unknown_kind`).
    pub received: u64,
    pub gaps: u64,
    pub reordered: u64,
    pub duplicates: u64,
    pub corrupt: u64,
    pub unknown_kind: u64,
    pub restarts: u64,
    pub latency: LatencyStats,
    window: SeqWindow,
}

impl Default for LinkStats {
    fn default() -> Self {
        Self::new()
    }
}

impl LinkStats {
    pub const fn new() -> Self {
        LinkStats {
            received: 0,
            gaps: 0,
            reordered: 0,
            duplicates: 0,
            corrupt: 0,
            unknown_kind: 0,
            restarts: 0,
            latency: LatencyStats {
                count: 0,
                min_ns: 0,
                max_ns: 0,
                sum_ns: 0,
                clock_mismatch: 0,
            },
            window: SeqWindow::new(),
        }
    }

    /// Decodes one datagram or frame payload, books it and returns the packet.
    /// A decode error is counted in `corrupt`, except `BadKind` with a valid CRC, which is
    /// counted in `unknown_kind` and whose sequence number is booked.
    pub fn ingest(&mut self, bytes: &[u8], now_ns: u64) -> Result<Accepted, DecodeError> {
        let repr = match Repr::from_bytes(bytes) {
            Ok(repr) => repr,
            Err(e @ DecodeError::BadKind { .. }) => {
                let packet = Packet::new_unchecked(bytes);
                if packet.check_len().is_ok() && packet.check_crc().is_ok() {
                    self.unknown_kind += 1;
                    self.on_sequence(packet.sequence());
                } else {
                    self.corrupt += 1;
                }
                return Err(e);
            }
            Err(e) => {
                self.corrupt += 1;
                return Err(e);
            }
        };
        let arrival = self.on_sequence(repr.sequence);
        let latency_ns = match (&repr.message, arrival) {
            (_, Arrival::Duplicate) => None,
            (Message::Pose(pose), _) => match now_ns.checked_sub(pose.ts_capture_ns) {
                Some(latency_ns) => {
                    self.latency.record(latency_ns);
                    Some(latency_ns)
                }
                None => {
                    self.latency.clock_mismatch += 1;
                    None
                }
            },
            _ => None,
        };
        Ok(Accepted {
            repr,
            arrival,
            latency_ns,
        })
    }

    /// The sender restarted, as an authenticated new boot says (`link::secure`): its
    /// sequence numbers start over, so the window starts over (and a restart is counted
    /// if one was running). Nothing is inferred from the numbers themselves.
    pub fn new_session(&mut self) {
        if self.window.started {
            self.restarts += 1;
        }
        self.window = SeqWindow::new();
    }

    /// Counts a frame that was dropped before it could be parsed (COBS error, overflow).
    pub fn record_corrupt(&mut self) {
        self.corrupt += 1;
    }

    /// Books one sequence number (of a packet known to be intact).
    pub fn on_sequence(&mut self, sequence: u32) -> Arrival {
        // A late number older than the first one seen was never counted as a gap.
        let before_first = self.window.before_first(sequence);
        let arrival = self.window.classify(sequence);
        match arrival {
            Arrival::First | Arrival::InOrder => self.received += 1,
            Arrival::Gap { missing } => {
                self.received += 1;
                self.gaps += u64::from(missing);
            }
            Arrival::Reordered => {
                self.received += 1;
                self.reordered += 1;
                if !before_first {
                    self.gaps = self.gaps.saturating_sub(1);
                }
            }
            Arrival::Duplicate => self.duplicates += 1,
            Arrival::Restart => {
                self.received += 1;
                self.restarts += 1;
            }
        }
        arrival
    }
}

/// The highest sequence number seen and a bitmap of the `WINDOW` numbers up to it.
#[derive(Debug, Clone)]
struct SeqWindow {
    started: bool,
    highest: u32,
    /// The first number seen, while it is still inside the window.
    first: Option<u32>,
    /// Bit `s % WINDOW` set: `s` (within `highest - WINDOW + 1 ..= highest`) arrived.
    seen: [u64; WINDOW_WORDS],
}

impl SeqWindow {
    const fn new() -> Self {
        SeqWindow {
            started: false,
            highest: 0,
            first: None,
            seen: [0; WINDOW_WORDS],
        }
    }

    fn bit(sequence: u32) -> (usize, u64) {
        let slot = (sequence % WINDOW) as usize;
        (slot / 64, 1u64 << (slot % 64))
    }
    fn is_seen(&self, sequence: u32) -> bool {
        let (word, mask) = Self::bit(sequence);
        self.seen.get(word).is_some_and(|w| w & mask != 0)
    }
    fn mark(&mut self, sequence: u32) {
        let (word, mask) = Self::bit(sequence);
        if let Some(w) = self.seen.get_mut(word) {
            *w |= mask;
        }
    }
    fn clear(&mut self, sequence: u32) {
        let (word, mask) = Self::bit(sequence);
        if let Some(w) = self.seen.get_mut(word) {
            *w &= !mask;
        }
    }
    fn start_at(&mut self, sequence: u32) {
        self.started = true;
        self.highest = sequence;
        self.first = Some(sequence);
        self.seen = [0; WINDOW_WORDS];
        self.mark(sequence);
    }

    /// Classifies `sequence` and updates the window.
    fn classify(&mut self, sequence: u32) -> Arrival {
        if !self.started {
            self.start_at(sequence);
            return Arrival::First;
        }
        // Serial-number arithmetic (RFC 1982): the signed distance from the highest.
        let ahead = sequence.wrapping_sub(self.highest) as i32;
        if ahead > 0 {
            let ahead = ahead as u32;
            // Clear the slots of the numbers skipped over (they have not arrived).
            for step in 1..=ahead.min(WINDOW) {
                self.clear(self.highest.wrapping_add(step));
            }
            self.highest = sequence;
            self.mark(sequence);
            if let Some(first) = self.first {
                if sequence.wrapping_sub(first) >= WINDOW {
                    self.first = None;
                }
            }
            return if ahead == 1 {
                Arrival::InOrder
            } else {
                Arrival::Gap { missing: ahead - 1 }
            };
        }
        let behind = ahead.unsigned_abs();
        if behind >= WINDOW {
            self.start_at(sequence);
            return Arrival::Restart;
        }
        if self.is_seen(sequence) {
            return Arrival::Duplicate;
        }
        self.mark(sequence);
        Arrival::Reordered
    }

    /// Whether `sequence` (behind the highest) precedes the first number seen.
    fn before_first(&self, sequence: u32) -> bool {
        self.first
            .is_some_and(|first| (sequence.wrapping_sub(first) as i32) < 0)
    }
}

#[cfg(test)]
mod tests {
    use super::super::wire::{Heartbeat, Message, LinkPose, Repr, NUM_JOINTS, MAX_PACKET_LEN};
    use super::*;

    fn counts(stats: &LinkStats) -> [u64; 5] {
        [
            stats.received,
            stats.gaps,
            stats.reordered,
            stats.duplicates,
            stats.restarts,
        ]
    }

    #[test]
    fn in_order_gap_late_duplicate() {
        let mut stats = LinkStats::new();
        assert_eq!(stats.on_sequence(10), Arrival::First);
        assert_eq!(stats.on_sequence(11), Arrival::InOrder);
        assert_eq!(stats.on_sequence(15), Arrival::Gap { missing: 3 });
        assert_eq!(counts(&stats), [3, 3, 0, 0, 0]);
        // 13 arrives late: reordered, no longer a gap.
        assert_eq!(stats.on_sequence(13), Arrival::Reordered);
        assert_eq!(counts(&stats), [4, 2, 1, 0, 0]);
        assert_eq!(stats.on_sequence(13), Arrival::Duplicate);
        assert_eq!(stats.on_sequence(15), Arrival::Duplicate);
        assert_eq!(stats.on_sequence(11), Arrival::Duplicate);
        assert_eq!(counts(&stats), [4, 2, 1, 3, 0]);
        // Older than the first packet: late, but never counted as a gap.
        assert_eq!(stats.on_sequence(9), Arrival::Reordered);
        assert_eq!(stats.on_sequence(9), Arrival::Duplicate);
        assert_eq!(counts(&stats), [5, 2, 2, 4, 0]);
    }

    #[test]
    fn wraparound_is_seamless() {
        let mut stats = LinkStats::new();
        stats.on_sequence(u32::MAX - 1);
        assert_eq!(stats.on_sequence(u32::MAX), Arrival::InOrder);
        assert_eq!(stats.on_sequence(0), Arrival::InOrder);
        assert_eq!(stats.on_sequence(3), Arrival::Gap { missing: 2 });
        assert_eq!(stats.on_sequence(1), Arrival::Reordered);
        assert_eq!(stats.on_sequence(u32::MAX), Arrival::Duplicate);
        assert_eq!(counts(&stats), [5, 1, 1, 1, 0]);
    }

    #[test]
    fn window_edges_and_restart() {
        let mut stats = LinkStats::new();
        stats.on_sequence(5000);
        stats.on_sequence(5000 + WINDOW + 10);
        assert_eq!(stats.gaps, u64::from(WINDOW) + 9);
        // Just inside the window: late.
        assert_eq!(stats.on_sequence(5000 + 11), Arrival::Reordered);
        // The slot of a number skipped over by a long jump was cleared, so a number that
        // aliases an old slot is not taken for a duplicate.
        assert_eq!(stats.on_sequence(5000 + 12), Arrival::Reordered);
        // Far behind: the sender restarted.
        assert_eq!(stats.on_sequence(0), Arrival::Restart);
        assert_eq!(stats.on_sequence(1), Arrival::InOrder);
        assert_eq!(stats.restarts, 1);
        assert_eq!(stats.gaps, u64::from(WINDOW) + 7);
    }

    fn pose_bytes(sequence: u32, ts_capture_ns: u64, buf: &mut [u8; MAX_PACKET_LEN]) -> &[u8] {
        let repr = Repr {
            sequence,
            ts_emit_ns: ts_capture_ns + 5,
            message: Message::Pose(LinkPose {
                ts_capture_ns,
                confidence: 1.0,
                joints_in_head_m: [[0.25; 3]; NUM_JOINTS],
                rotations: None,
                betas: None,
                root_relative: false,
                in_view_mask: None,
            }),
        };
        repr.write_to(buf)
    }

    #[test]
    fn ingest_counts_latency_corrupt_and_unknown() {
        let mut stats = LinkStats::new();
        let mut buf = [0u8; MAX_PACKET_LEN];
        let accepted = stats.ingest(pose_bytes(1, 1_000, &mut buf), 1_250);
        assert_eq!(
            accepted.map(|a| (a.arrival, a.latency_ns)),
            Ok((Arrival::First, Some(250)))
        );
        // A duplicate carries no latency sample.
        let accepted = stats.ingest(pose_bytes(1, 1_000, &mut buf), 9_999);
        assert_eq!(
            accepted.map(|a| (a.arrival, a.latency_ns)),
            Ok((Arrival::Duplicate, None))
        );
        // Capture after now: another clock.
        let accepted = stats.ingest(pose_bytes(2, 5_000, &mut buf), 4_000);
        assert_eq!(accepted.map(|a| a.latency_ns), Ok(None));
        assert_eq!(
            stats.latency,
            LatencyStats {
                count: 1,
                min_ns: 250,
                max_ns: 250,
                sum_ns: 250,
                clock_mismatch: 1
            }
        );
        // A flipped bit: corrupt, sequence not booked.
        let bytes = pose_bytes(3, 6_000, &mut buf);
        let mut broken = [0u8; MAX_PACKET_LEN];
        broken[..bytes.len()].copy_from_slice(bytes);
        broken[100] ^= 4;
        assert!(matches!(
            stats.ingest(&broken[..bytes.len()], 7_000),
            Err(DecodeError::Checksum { .. })
        ));
        // A CRC-valid packet of a future kind: not corrupt, sequence booked.
        let hb = Repr {
            sequence: 4,
            ts_emit_ns: 1,
            message: Message::Heartbeat(Heartbeat {
                frames_captured: 0,
                frames_dropped: 0,
                uptime_ns: 0,
            }),
        };
        let len = hb.write_to(&mut buf).len();
        let mut packet = Packet::new_unchecked(&mut buf[..len]);
        packet.set_kind_raw(77);
        packet.fill_crc();
        assert_eq!(
            stats.ingest(&buf[..len], 8_000).map(|a| a.arrival),
            Err(DecodeError::BadKind { found: 77 })
        );
        // Its kind flipped by noise instead (CRC broken): corrupt.
        buf[20] ^= 1;
        assert!(stats.ingest(&buf[..len], 8_000).is_err());
        assert_eq!(
            (
                stats.corrupt,
                stats.unknown_kind,
                stats.received,
                stats.duplicates,
                stats.gaps
            ),
            (2, 1, 3, 1, 1)
        );
        stats.record_corrupt();
        assert_eq!(stats.corrupt, 3);
    }
}
