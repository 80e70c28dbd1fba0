//! Latest-frame-wins handoff between the capture thread and the inference thread.
//!
//! Contract:
//! - Fixed capacity: three frame buffers, each `capacity` bytes, allocated once in
//!   [`Mailbox::new`]. Nothing is allocated afterwards.
//! - The producer ([`Mailbox::publish`]) copies a frame into a free buffer and makes it the
//!   latest. If the previous latest frame was never taken, it is dropped and counted as
//!   stale: the consumer always gets the newest frame, so latency stays bounded when
//!   inference is slower than the camera.
//! - The consumer ([`Mailbox::take`]) blocks until a frame newer than the last one it took
//!   is there (or the mailbox is closed), then holds that buffer until it takes the next.
//! - Three buffers are enough: one held by the consumer, one latest, one being written.
//!   The copy happens under the lock so the producer never waits for inference; a frame
//!   copy (a few hundred kB) is far shorter than a frame period.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// What the capture side knows about a frame, carried with its bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameInfo {
    /// V4L2 sequence number (or the recording's).
    pub seq: u32,
    /// Monotonic capture timestamp, ns.
    pub ts_capture_ns: u64,
    /// Frames the source itself lost before this one (sequence gaps).
    pub source_gap: u32,
}

const SLOTS: usize = 3;

struct Slot {
    data: Vec<u8>,
    len: usize,
    info: FrameInfo,
}

struct Inner {
    slots: [Slot; SLOTS],
    /// Slot holding the newest published frame not yet taken.
    latest: Option<usize>,
    /// Slot the consumer is reading.
    held: Option<usize>,
    closed: bool,
    published: u64,
    stale_dropped: u64,
}

/// Counters of a mailbox, for status packets and the profiler.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MailboxStats {
    pub published: u64,
    pub stale_dropped: u64,
}

/// Errors from [`Mailbox::publish`].
#[derive(Debug, PartialEq, Eq)]
pub enum PublishError {
    /// The frame is larger than the mailbox's buffers.
    TooLarge { len: usize, capacity: usize },
    /// The consumer is gone.
    Closed,
}

impl std::fmt::Display for PublishError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PublishError::TooLarge { len, capacity } => write!(
                f,
                "frame of {len} bytes exceeds the handoff buffer capacity of {capacity} bytes"
            ),
            PublishError::Closed => write!(f, "the inference side has stopped"),
        }
    }
}

impl std::error::Error for PublishError {}

/// The shared state. Build it with [`channel`]: one [`Producer`] (cloneable) and one
/// [`Consumer`] (unique), so that only one side ever holds a buffer.
pub struct Mailbox {
    inner: Mutex<Inner>,
    ready: Condvar,
    capacity: usize,
}

/// The buffer size a handoff needs for frames of `layout`: the payload of a raw format;
/// for MJPEG (compressed, variable) the size of the decoded frame, at least 64 KiB.
pub fn capacity_for(layout: &crate::frame::FrameLayout) -> usize {
    match layout.pixel_format {
        crate::frame::PixelFormat::Mjpeg => layout.rgb8_len().max(1 << 16),
        _ => usize::try_from(layout.min_payload_len()).unwrap_or(usize::MAX),
    }
}

/// A handoff with buffers of `capacity` bytes.
pub fn channel(capacity: usize) -> (Producer, Consumer) {
    let m = Arc::new(Mailbox::new(capacity));
    (Producer { mailbox: m.clone() }, Consumer { mailbox: m })
}

/// The capture end.
#[derive(Clone)]
pub struct Producer {
    mailbox: Arc<Mailbox>,
}

impl Producer {
    /// See [`Mailbox::publish`].
    pub fn publish(&self, info: FrameInfo, bytes: &[u8]) -> Result<(), PublishError> {
        self.mailbox.publish(info, bytes)
    }
    pub fn close(&self) {
        self.mailbox.close()
    }
    /// See [`Mailbox::wait_idle`]: `true` once the consumer has taken the latest frame.
    pub fn wait_idle(&self, timeout: Duration) -> bool {
        self.mailbox.wait_idle(timeout)
    }
    pub fn stats(&self) -> MailboxStats {
        self.mailbox.stats()
    }
    pub fn capacity(&self) -> usize {
        self.mailbox.capacity
    }
}

/// A frame the consumer holds until its next [`Mailbox::take`].
pub struct Taken<'a> {
    pub info: FrameInfo,
    pub bytes: &'a [u8],
}

impl Mailbox {
    fn new(capacity: usize) -> Self {
        let slot = || Slot { data: vec![0u8; capacity], len: 0, info: FrameInfo::default() };
        Mailbox {
            inner: Mutex::new(Inner {
                slots: [slot(), slot(), slot()],
                latest: None,
                held: None,
                closed: false,
                published: 0,
                stale_dropped: 0,
            }),
            ready: Condvar::new(),
            capacity,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic on the other thread must not take this one down with a poisoned lock:
        // the data is plain bytes and counters, still consistent.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Copy `bytes` in as the newest frame.
    fn publish(&self, info: FrameInfo, bytes: &[u8]) -> Result<(), PublishError> {
        if bytes.len() > self.capacity {
            return Err(PublishError::TooLarge { len: bytes.len(), capacity: self.capacity });
        }
        let mut g = self.lock();
        if g.closed {
            return Err(PublishError::Closed);
        }
        // A free slot: neither held by the consumer nor the unconsumed latest, unless the
        // latest is the only candidate (then it is overwritten: it was stale anyway).
        let free = (0..SLOTS).find(|&i| Some(i) != g.held && Some(i) != g.latest);
        let idx = match free {
            Some(i) => i,
            None => return Err(PublishError::Closed), // unreachable with 3 slots
        };
        if g.latest.is_some() {
            g.stale_dropped += 1;
        }
        let slot = &mut g.slots[idx];
        slot.data[..bytes.len()].copy_from_slice(bytes);
        slot.len = bytes.len();
        slot.info = info;
        g.latest = Some(idx);
        g.published += 1;
        drop(g);
        self.ready.notify_one();
        Ok(())
    }

    /// Wait up to `timeout` for a frame newer than the one last taken, and hold it.
    /// `Ok(None)` on timeout; `Err(())` once the mailbox is closed and drained.
    fn take(&self, timeout: Duration) -> Result<Option<Taken<'_>>, Closed> {
        let mut g = self.lock();
        // Release the previously held buffer.
        g.held = None;
        let deadline = std::time::Instant::now() + timeout;
        while g.latest.is_none() {
            if g.closed {
                return Err(Closed);
            }
            let now = std::time::Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let (ng, _) = self
                .ready
                .wait_timeout(g, deadline - now)
                .unwrap_or_else(|p| p.into_inner());
            g = ng;
        }
        let idx = match g.latest.take() {
            Some(i) => i,
            None => return Ok(None),
        };
        g.held = Some(idx);
        let info = g.slots[idx].info;
        let len = g.slots[idx].len;
        let ptr = g.slots[idx].data.as_ptr();
        drop(g);
        // Wake a producer waiting in `wait_idle`.
        self.ready.notify_all();
        // SAFETY: slot `idx` is marked held, and `publish` never writes a held slot; the
        // slot vectors are never reallocated after `new`. Only the unique `Consumer` calls
        // `take`, through `&mut self`, and the returned `Taken` borrows that consumer, so
        // the slice is gone before the next `take` releases the slot.
        let bytes = unsafe { std::slice::from_raw_parts(ptr, len) };
        Ok(Some(Taken { info, bytes }))
    }

    /// Block until the latest frame has been taken (or `timeout`, or closed). A lossless
    /// producer (a recording replayed as fast as possible) calls this before publishing,
    /// so no frame is dropped as stale.
    fn wait_idle(&self, timeout: Duration) -> bool {
        let mut g = self.lock();
        let deadline = std::time::Instant::now() + timeout;
        while g.latest.is_some() && !g.closed {
            let now = std::time::Instant::now();
            if now >= deadline {
                return false;
            }
            let (ng, _) = self.ready.wait_timeout(g, deadline - now).unwrap_or_else(|p| p.into_inner());
            g = ng;
        }
        true
    }

    /// Stop: wake the consumer, refuse further frames.
    fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    fn stats(&self) -> MailboxStats {
        let g = self.lock();
        MailboxStats { published: g.published, stale_dropped: g.stale_dropped }
    }
}

/// The mailbox was closed and nothing newer is left.
#[derive(Debug, PartialEq, Eq)]
pub struct Closed;

/// The inference end: taking through `&mut self` ensures the previous [`Taken`] is
/// dropped before the next take releases its buffer.
pub struct Consumer {
    mailbox: Arc<Mailbox>,
}

impl Consumer {
    pub fn stats(&self) -> MailboxStats {
        self.mailbox.stats()
    }

    /// Stop the producer side too (it gets [`PublishError::Closed`]).
    pub fn close(&self) {
        self.mailbox.close()
    }

    /// Wait up to `timeout` for a frame newer than the one last taken, and hold it.
    /// `Ok(None)` on timeout; `Err(Closed)` once the mailbox is closed and drained.
    pub fn take(&mut self, timeout: Duration) -> Result<Option<Taken<'_>>, Closed> {
        self.mailbox.take(timeout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(seq: u32) -> FrameInfo {
        FrameInfo { seq, ts_capture_ns: seq as u64 * 1000, source_gap: 0 }
    }

    #[test]
    fn newest_frame_wins_and_stale_are_counted() {
        let (m, mut c) = channel(8);
        m.publish(info(1), &[1]).unwrap();
        m.publish(info(2), &[2, 2]).unwrap();
        m.publish(info(3), &[3, 3, 3]).unwrap();
        let t = c.take(Duration::from_millis(10)).unwrap().unwrap();
        assert_eq!(t.info.seq, 3);
        assert_eq!(t.bytes, &[3, 3, 3]);
        assert_eq!(m.stats().stale_dropped, 2);
        // Nothing newer: times out.
        assert!(c.take(Duration::from_millis(5)).unwrap().is_none());
    }

    #[test]
    fn held_buffer_is_never_overwritten() {
        let (m, mut c) = channel(4);
        m.publish(info(1), &[1, 1, 1, 1]).unwrap();
        let t = c.take(Duration::from_millis(10)).unwrap().unwrap();
        for s in 2..50u8 {
            m.publish(info(s as u32), &[s; 4]).unwrap();
        }
        assert_eq!(t.bytes, &[1, 1, 1, 1]);
        let t2 = c.take(Duration::from_millis(10)).unwrap().unwrap();
        assert_eq!(t2.info.seq, 49);
        assert_eq!(t2.bytes, &[49; 4]);
    }

    #[test]
    fn wait_idle_returns_once_taken() {
        let (m, mut c) = channel(4);
        assert!(m.wait_idle(Duration::from_millis(1)));
        m.publish(info(1), &[1]).unwrap();
        assert!(!m.wait_idle(Duration::from_millis(5)));
        let p = {
            let m = m.clone();
            std::thread::spawn(move || m.wait_idle(Duration::from_secs(5)))
        };
        std::thread::sleep(Duration::from_millis(20));
        assert!(c.take(Duration::from_millis(10)).unwrap().is_some());
        assert!(p.join().unwrap());
    }

    #[test]
    fn too_large_and_closed() {
        let (m, mut c) = channel(2);
        assert_eq!(
            m.publish(info(1), &[0; 3]),
            Err(PublishError::TooLarge { len: 3, capacity: 2 })
        );
        m.close();
        assert_eq!(m.publish(info(1), &[0; 1]), Err(PublishError::Closed));
        assert!(c.take(Duration::from_millis(1)).is_err());
    }

    #[test]
    fn threaded_consumer_sees_increasing_sequences() {
        let (m, mut c) = channel(64);
        let p = {
            let m = m.clone();
            std::thread::spawn(move || {
                for s in 1..=2000u32 {
                    let bytes = [s as u8; 64];
                    m.publish(info(s), &bytes).unwrap();
                }
                m.close();
            })
        };
        let mut last = 0u32;
        let mut taken = 0u64;
        loop {
            match c.take(Duration::from_millis(100)) {
                Ok(Some(t)) => {
                    assert!(t.info.seq > last, "sequence went back: {} after {}", t.info.seq, last);
                    assert!(t.bytes.iter().all(|&b| b == t.info.seq as u8), "torn frame");
                    last = t.info.seq;
                    taken += 1;
                }
                Ok(None) => {}
                Err(Closed) => break,
            }
        }
        p.join().unwrap();
        let st = m.stats();
        assert_eq!(st.published, 2000);
        // Every published frame was either taken or dropped as stale.
        assert_eq!(taken + st.stale_dropped, 2000);
    }
}
