//! COBS framing of link packets over a byte stream (UART, USB serial, a qemu serial port).
//!
//! Contract (`PROTOCOL.md`, "Serial framing"): each packet is COBS-encoded (so it holds
//! no `0x00`) and followed by one `0x00` delimiter. [`FramedWriter`] also sends a lone
//! `0x00` before its first frame and before the first frame after a failed write, so a
//! receiver that was in the middle of garbage or of a cut frame starts clean. Empty
//! frames (`0x00 0x00`) carry nothing and are skipped.
//!
//! [`FrameDecoder`] takes bytes in chunks of any size (one byte, a whole file) and yields
//! each complete frame, decoded, from its fixed internal buffer. It resynchronises at
//! every delimiter: garbage, a cut frame or a lost delimiter costs the frames it touches
//! and nothing after the next `0x00`. A frame longer than any packet is dropped up to its
//! delimiter and counted as an overflow. The packet inside a frame is checked by
//! [`Repr::parse`](super::Repr::parse) (CRC), not here.

use super::secure::{Sealer, MAX_SEALED_LEN};
use super::wire::{Message, Repr, SequenceCounter, MAX_PACKET_LEN};

/// The longest frame payload: a sealed packet (`link::secure`); a plaintext packet is
/// shorter.
pub const MAX_FRAME_PAYLOAD: usize = MAX_SEALED_LEN;
/// The longest COBS-encoded payload (without its delimiter).
pub const MAX_ENCODED_LEN: usize = cobs::max_encoding_length(MAX_FRAME_PAYLOAD);
/// The longest frame on the wire: the encoded packet, its delimiter, and the sync byte
/// the writer may put before it.
pub const MAX_FRAME_LEN: usize = MAX_ENCODED_LEN + 2;

const _: () = assert!(MAX_ENCODED_LEN == MAX_FRAME_PAYLOAD + 4);

const DELIMITER: u8 = 0x00;

/// Why a frame could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError<E: core::fmt::Debug> {
    /// The byte sink failed; the frame may be partly on the wire (the next frame starts
    /// with a sync byte, so only this one is lost).
    #[error("link write failed: {0:?}")]
    Io(E),
    /// The byte sink accepted zero bytes of a non-empty write (it is full or closed).
    #[error("link write failed: the sink accepted 0 bytes, expected at least 1")]
    WriteZero,
    /// The message failed the value checks ([`Repr::check_values`]); nothing was written.
    #[error("link packet not sent: {0}")]
    Invalid(super::wire::DecodeError),
    /// The secure envelope refused the packet; nothing was written.
    #[error("link packet not sealed: {0}")]
    Seal(super::secure::SealError),
    /// A raw payload longer than `MAX_FRAME_PAYLOAD`; nothing was written.
    #[error("link packet not sent: {len} bytes, expected at most {max}")]
    TooLong { len: usize, max: usize },
}

/// Writes COBS frames to `W`, one whole frame per call.
///
/// Holds a packet, a payload and a frame buffer (~2.3 KiB) and the sender's sequence
/// counter; allocates nothing. [`FramedWriter::with_sealer`] seals every packet
/// (`link::secure`) before framing.
pub struct FramedWriter<W: embedded_io::Write> {
    inner: W,
    plain: [u8; MAX_PACKET_LEN],
    packet: [u8; MAX_FRAME_PAYLOAD],
    frame: [u8; MAX_FRAME_LEN],
    sealer: Option<Sealer>,
    sequence: SequenceCounter,
    needs_sync: bool,
}

impl<W: embedded_io::Write> FramedWriter<W> {
    /// A writer whose first packet gets sequence number 0.
    pub fn new(inner: W) -> Self {
        Self::with_sequence(inner, 0)
    }

    /// A writer whose next [`FramedWriter::send`] uses `sequence`.
    pub fn with_sequence(inner: W, sequence: u32) -> Self {
        FramedWriter {
            inner,
            plain: [0; MAX_PACKET_LEN],
            packet: [0; MAX_FRAME_PAYLOAD],
            frame: [0; MAX_FRAME_LEN],
            sealer: None,
            sequence: SequenceCounter::starting_at(sequence),
            needs_sync: true,
        }
    }

    /// Seals every packet from now on (`PROTOCOL.md` "Secure envelope").
    pub fn with_sealer(mut self, sealer: Sealer) -> Self {
        self.sealer = Some(sealer);
        self
    }

    /// Stamps `message` with the next sequence number and `ts_emit_ns`, and writes it.
    /// Returns the sequence number used. The counter advances even when the write fails,
    /// so the receiver sees the lost packet as a gap.
    pub fn send(&mut self, ts_emit_ns: u64, message: &Message) -> Result<u32, LinkError<W::Error>> {
        let repr = self.sequence.stamp(ts_emit_ns, message);
        self.send_repr(&repr)?;
        Ok(repr.sequence)
    }

    /// Writes `repr` as one frame (its sequence number as given; the counter is untouched).
    pub fn send_repr(&mut self, repr: &Repr) -> Result<(), LinkError<W::Error>> {
        repr.check_values().map_err(LinkError::Invalid)?;
        let len = match &mut self.sealer {
            None => {
                let plain = repr.write_to(&mut self.plain);
                let n = plain.len();
                self.packet[..n].copy_from_slice(plain);
                n
            }
            Some(sealer) => {
                let plain = repr.write_to(&mut self.plain);
                sealer.seal(plain, &mut self.packet).map_err(LinkError::Seal)?.len()
            }
        };
        self.write_encoded(len)
    }

    /// Writes raw payload bytes as one frame (for tests and relays; not checked, not sealed).
    pub fn write_frame(&mut self, packet: &[u8]) -> Result<(), LinkError<W::Error>> {
        let Some(dst) = self.packet.get_mut(..packet.len()) else {
            return Err(LinkError::TooLong {
                len: packet.len(),
                max: MAX_FRAME_PAYLOAD,
            });
        };
        dst.copy_from_slice(packet);
        self.write_encoded(packet.len())
    }

    /// Flushes the sink.
    pub fn flush(&mut self) -> Result<(), LinkError<W::Error>> {
        self.inner.flush().map_err(LinkError::Io)
    }

    /// The sequence number the next `send` will use.
    pub fn next_sequence(&self) -> u32 {
        self.sequence.peek()
    }

    pub fn inner(&self) -> &W {
        &self.inner
    }
    pub fn inner_mut(&mut self) -> &mut W {
        &mut self.inner
    }
    pub fn into_inner(self) -> W {
        self.inner
    }

    /// Encodes `self.packet[..len]` into `self.frame` and writes the frame.
    fn write_encoded(&mut self, len: usize) -> Result<(), LinkError<W::Error>> {
        let start = usize::from(self.needs_sync);
        let source = self.packet.get(..len).unwrap_or(&[]);
        let (head, body) = self.frame.split_at_mut(start);
        if let Some(sync) = head.first_mut() {
            *sync = DELIMITER;
        }
        // `body` holds MAX_ENCODED_LEN + 1 bytes and `len <= MAX_FRAME_PAYLOAD`, so the
        // encoding and its delimiter always fit; the error arm is unreachable.
        let encoded = cobs::try_encode(source, body).map_err(|_| LinkError::TooLong {
            len,
            max: MAX_FRAME_PAYLOAD,
        })?;
        if let Some(delimiter) = body.get_mut(encoded) {
            *delimiter = DELIMITER;
        }
        let total = start + encoded + 1;
        let mut rest = self.frame.get(..total).unwrap_or(&[]);
        // `embedded_io::Write::write` may write fewer bytes than asked: loop.
        while !rest.is_empty() {
            match self.inner.write(rest) {
                Ok(0) => {
                    self.needs_sync = true;
                    return Err(LinkError::WriteZero);
                }
                Ok(n) => rest = rest.get(n..).unwrap_or(&[]),
                Err(e) => {
                    self.needs_sync = true;
                    return Err(LinkError::Io(e));
                }
            }
        }
        self.needs_sync = false;
        Ok(())
    }
}

/// Why a frame was dropped by [`FrameDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FramingError {
    /// More bytes before a delimiter than any encoded packet has.
    #[error("link frame: more than {capacity} bytes before the 0x00 delimiter, expected at most {capacity} (dropped up to the delimiter)")]
    Overflow { capacity: usize },
    /// Not a valid COBS encoding (a code byte points past the frame's end).
    #[error("link frame: {len} bytes that are not a valid COBS encoding")]
    Malformed { len: usize },
}

/// What a [`FrameDecoder`] has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Bytes pushed in.
    pub bytes: u64,
    /// Frames decoded (their packets may still fail the CRC).
    pub frames: u64,
    /// Frames dropped for being too long.
    pub overflows: u64,
    /// Frames dropped for invalid COBS.
    pub malformed: u64,
}

/// Streaming COBS frame decoder with a fixed buffer of [`MAX_ENCODED_LEN`] bytes.
#[derive(Debug, Clone)]
pub struct FrameDecoder {
    buf: [u8; MAX_ENCODED_LEN],
    len: usize,
    discarding: bool,
    stats: FrameStats,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    pub const fn new() -> Self {
        FrameDecoder {
            buf: [0; MAX_ENCODED_LEN],
            len: 0,
            discarding: false,
            stats: FrameStats {
                bytes: 0,
                frames: 0,
                overflows: 0,
                malformed: 0,
            },
        }
    }

    /// Consumes bytes from the front of `input` up to and including the next delimiter
    /// and returns that frame's decoded bytes (or why it was dropped); `None` when
    /// `input` ran out first (the partial frame is kept for the next call). Call in a
    /// loop until `None`:
    ///
    /// ```
    /// # use f2m_runtime::link::FrameDecoder;
    /// let mut decoder = FrameDecoder::new();
    /// let mut input: &[u8] = &[0x03, 0x11, 0x22, 0x00, 0x02, 0x33];
    /// assert_eq!(decoder.next_frame(&mut input), Some(Ok(&[0x11, 0x22][..])));
    /// assert_eq!(decoder.next_frame(&mut input), None); // 0x02 0x33 waits for its 0x00
    /// ```
    pub fn next_frame(&mut self, input: &mut &[u8]) -> Option<Result<&[u8], FramingError>> {
        while let Some((&byte, rest)) = input.split_first() {
            *input = rest;
            self.stats.bytes += 1;
            if byte != DELIMITER {
                if self.discarding {
                    continue;
                }
                match self.buf.get_mut(self.len) {
                    Some(slot) => {
                        *slot = byte;
                        self.len += 1;
                    }
                    None => self.discarding = true,
                }
                continue;
            }
            let len = core::mem::take(&mut self.len);
            if core::mem::take(&mut self.discarding) {
                self.stats.overflows += 1;
                return Some(Err(FramingError::Overflow {
                    capacity: MAX_ENCODED_LEN,
                }));
            }
            if len == 0 {
                continue;
            }
            let encoded = self.buf.get_mut(..len).unwrap_or(&mut []);
            return Some(match cobs::decode_in_place(encoded) {
                Ok(decoded) => {
                    self.stats.frames += 1;
                    Ok(self.buf.get(..decoded).unwrap_or(&[]))
                }
                Err(_) => {
                    self.stats.malformed += 1;
                    Err(FramingError::Malformed { len })
                }
            });
        }
        None
    }

    /// Forgets a partial frame (e.g. after reopening the port).
    pub fn reset(&mut self) {
        self.len = 0;
        self.discarding = false;
    }

    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Bytes of a frame begun but not yet ended by a delimiter (e.g. at the end of a
    /// file that was cut mid-frame).
    pub fn pending_len(&self) -> usize {
        self.len
    }
}

#[cfg(test)]
mod tests {
    use super::super::wire::{Heartbeat, Message, Repr};
    use super::*;

    /// A sink that takes at most `max` bytes per write and records them.
    struct Trickle {
        data: [u8; 4096],
        len: usize,
        max: usize,
        fail_after: Option<usize>,
    }

    impl Trickle {
        fn new(max: usize) -> Self {
            Trickle {
                data: [0; 4096],
                len: 0,
                max,
                fail_after: None,
            }
        }
    }

    #[derive(Debug)]
    struct Broken;
    impl embedded_io::Error for Broken {
        fn kind(&self) -> embedded_io::ErrorKind {
            embedded_io::ErrorKind::Other
        }
    }
    impl embedded_io::ErrorType for Trickle {
        type Error = Broken;
    }
    impl embedded_io::Write for Trickle {
        fn write(&mut self, buf: &[u8]) -> Result<usize, Broken> {
            if self.fail_after.is_some_and(|n| self.len >= n) {
                return Err(Broken);
            }
            let n = buf.len().min(self.max).min(self.data.len() - self.len);
            self.data[self.len..self.len + n].copy_from_slice(&buf[..n]);
            self.len += n;
            Ok(n)
        }
        fn flush(&mut self) -> Result<(), Broken> {
            Ok(())
        }
    }

    fn heartbeat(frames: u32) -> Message {
        Message::Heartbeat(Heartbeat {
            frames_captured: frames,
            frames_dropped: 0,
            uptime_ns: 5,
        })
    }

    fn decode_all(stream: &[u8], chunk: usize) -> ([Option<Repr>; 8], usize, FrameStats) {
        let mut decoder = FrameDecoder::new();
        let mut out = [None; 8];
        let mut n = 0;
        for mut piece in stream.chunks(chunk) {
            while let Some(frame) = decoder.next_frame(&mut piece) {
                if let Ok(bytes) = frame {
                    if let Ok(repr) = Repr::from_bytes(bytes) {
                        out[n] = Some(repr);
                        n += 1;
                    }
                }
            }
        }
        (out, n, decoder.stats())
    }

    #[test]
    fn short_writes_still_give_whole_frames() {
        let sink = Trickle::new(3);
        let mut writer = FramedWriter::with_sequence(sink, u32::MAX);
        assert!(matches!(writer.send(10, &heartbeat(1)), Ok(u32::MAX)));
        assert!(matches!(writer.send(11, &heartbeat(2)), Ok(0)));
        let sink = writer.into_inner();
        let stream = &sink.data[..sink.len];
        // Sync byte, then frame, then frame (no second sync byte).
        assert_eq!(stream[0], 0);
        assert_eq!(stream.iter().filter(|&&b| b == 0).count(), 3);
        for chunk in [1, 2, 7, 4096] {
            let (reprs, n, stats) = decode_all(stream, chunk);
            assert_eq!(n, 2);
            assert_eq!(stats.frames, 2);
            assert_eq!(reprs[0].map(|r| r.sequence), Some(u32::MAX));
            assert_eq!(reprs[1].map(|r| (r.sequence, r.ts_emit_ns)), Some((0, 11)));
        }
    }

    #[test]
    fn failed_write_costs_one_frame() {
        let sink = Trickle::new(4096);
        let mut writer = FramedWriter::new(sink);
        assert!(writer.send(1, &heartbeat(1)).is_ok());
        // The next frame breaks after 10 bytes: a partial frame without its delimiter.
        writer.inner_mut().max = 10;
        writer.inner_mut().fail_after = Some(writer.inner().len + 10);
        assert!(matches!(
            writer.send(2, &heartbeat(2)),
            Err(LinkError::Io(Broken))
        ));
        writer.inner_mut().max = 4096;
        writer.inner_mut().fail_after = None;
        assert!(matches!(writer.send(3, &heartbeat(3)), Ok(2)));
        let sink = writer.into_inner();
        let (reprs, n, stats) = decode_all(&sink.data[..sink.len], 5);
        assert_eq!(n, 2);
        assert_eq!(reprs[0].map(|r| r.sequence), Some(0));
        assert_eq!(reprs[1].map(|r| r.sequence), Some(2));
        // The cut frame was terminated by the sync byte and failed as a packet.
        assert_eq!(stats.frames, 3);
    }

    #[test]
    fn zero_write_is_an_error() {
        let sink = Trickle::new(0);
        let mut writer = FramedWriter::new(sink);
        assert!(matches!(
            writer.send(1, &heartbeat(1)),
            Err(LinkError::WriteZero)
        ));
        assert_eq!(writer.next_sequence(), 1);
        assert!(matches!(
            writer.write_frame(&[1; MAX_FRAME_PAYLOAD + 1]),
            Err(LinkError::TooLong { .. })
        ));
    }

    #[test]
    fn garbage_and_overflow_resynchronise() {
        let sink = Trickle::new(4096);
        let mut writer = FramedWriter::new(sink);
        assert!(writer.send(1, &heartbeat(1)).is_ok());
        let sink = writer.into_inner();
        let synced = &sink.data[..sink.len];
        let frame = &synced[1..];
        let mut stream = [0u8; 4096];
        let mut n = 0;
        // Too long a run of non-zero bytes, then a frame with its sync byte (which ends
        // the run; without it the frame would be swallowed by the overflow).
        for b in stream[..MAX_ENCODED_LEN + 20].iter_mut() {
            *b = 0x41;
        }
        n += MAX_ENCODED_LEN + 20;
        stream[n..n + synced.len()].copy_from_slice(synced);
        n += synced.len();
        // Invalid COBS (code 0x09 with 2 bytes), then the frame again.
        stream[n..n + 4].copy_from_slice(&[0x09, 0x01, 0x02, 0x00]);
        n += 4;
        stream[n..n + frame.len()].copy_from_slice(frame);
        n += frame.len();
        let mut decoder = FrameDecoder::new();
        let mut input = &stream[..n];
        assert_eq!(
            decoder.next_frame(&mut input),
            Some(Err(FramingError::Overflow {
                capacity: MAX_ENCODED_LEN
            }))
        );
        assert!(
            matches!(decoder.next_frame(&mut input), Some(Ok(bytes)) if Repr::from_bytes(bytes).is_ok())
        );
        assert_eq!(
            decoder.next_frame(&mut input),
            Some(Err(FramingError::Malformed { len: 3 }))
        );
        assert!(
            matches!(decoder.next_frame(&mut input), Some(Ok(bytes)) if Repr::from_bytes(bytes).is_ok())
        );
        assert_eq!(decoder.next_frame(&mut input), None);
        assert_eq!(decoder.pending_len(), 0);
        let mut tail: &[u8] = &[0x05, 0x01];
        assert_eq!(decoder.next_frame(&mut tail), None);
        assert_eq!(decoder.pending_len(), 2);
        decoder.reset();
        assert_eq!(decoder.pending_len(), 0);
        n += 2;
        assert_eq!(
            decoder.stats(),
            FrameStats {
                bytes: n as u64,
                frames: 2,
                overflows: 1,
                malformed: 1
            }
        );
    }
}
