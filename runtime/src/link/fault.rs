//! Test-only fault injection for the link (`std`): a lossy, noisy channel on demand.
//!
//! [`FaultInjector`] takes units (UDP datagrams, or whole COBS frames of a byte stream)
//! one at a time and delivers each unchanged, or with exactly one fault: dropped, 1 to 3
//! distinct bits flipped, duplicated, delayed past the next unit (reordered), or cut
//! short (truncated; for a frame this removes its delimiter, so it runs into the next
//! frame, as a lost delimiter on a real line does). Every decision comes from a seeded
//! [`XorShift64`], so a failing run is reproduced by its seed, and every decision is
//! recorded in [`FaultInjector::log`] so that tests can predict exactly what a correct
//! receiver must accept, reject and count.
//!
//! [`TrickleSink`] is an `embedded_io::Write` byte sink that accepts a random number of
//! bytes per write, to exercise short-write handling.
//!
//! Allocates freely: this is test equipment, not a data path.

/// Marsaglia's xorshift64 (13, 7, 17): tiny, seeded, good enough to pick faults.
#[derive(Debug, Clone)]
pub struct XorShift64 {
    state: u64,
}

impl XorShift64 {
    /// Seed 0 (a fixed point of xorshift) is replaced by a constant.
    pub fn new(seed: u64) -> Self {
        XorShift64 {
            state: if seed == 0 {
                0x9e37_79b9_7f4a_7c15
            } else {
                seed
            },
        }
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.state;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.state = x;
        x
    }
    /// Uniform-ish in `0..n` (0 when `n == 0`; modulo bias is irrelevant here).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Probability of each fault per unit; they are exclusive, so their sum must be <= 1.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FaultConfig {
    pub drop: f64,
    pub flip: f64,
    pub duplicate: f64,
    pub reorder: f64,
    pub truncate: f64,
}

/// What happened to one unit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Fault {
    Dropped,
    /// Bit positions (byte * 8 + bit) flipped, distinct.
    Flipped {
        bits: Vec<usize>,
    },
    Duplicated,
    /// Held back and delivered after the next unit.
    Delayed,
    /// Cut to `len` bytes (`len < original length`).
    Truncated {
        len: usize,
    },
}

/// One entry of the injector's log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    /// Index of the unit among those pushed.
    pub unit: usize,
    /// `None`: delivered unchanged.
    pub fault: Option<Fault>,
}

/// One unit as it leaves the channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Delivered {
    pub unit: usize,
    pub bytes: Vec<u8>,
    /// The bytes are exactly those pushed.
    pub intact: bool,
}

/// A seeded lossy channel over units (datagrams or frames).
#[derive(Debug, Clone)]
pub struct FaultInjector {
    rng: XorShift64,
    config: FaultConfig,
    held: Option<Delivered>,
    pushed: usize,
    log: Vec<Record>,
}

impl FaultInjector {
    pub fn new(seed: u64, config: FaultConfig) -> Self {
        FaultInjector {
            rng: XorShift64::new(seed),
            config,
            held: None,
            pushed: 0,
            log: Vec::new(),
        }
    }

    /// Passes one unit through the channel, appending what comes out to `out`.
    pub fn push(&mut self, unit: &[u8], out: &mut Vec<Delivered>) {
        let index = self.pushed;
        self.pushed += 1;
        let fault = self.pick(unit.len());
        let deliver = |bytes: Vec<u8>| Delivered {
            unit: index,
            intact: bytes == unit,
            bytes,
        };
        match &fault {
            None => out.push(deliver(unit.to_vec())),
            Some(Fault::Dropped) => {}
            Some(Fault::Flipped { bits }) => {
                let mut bytes = unit.to_vec();
                for &bit in bits {
                    if let Some(b) = bytes.get_mut(bit / 8) {
                        *b ^= 1 << (bit % 8);
                    }
                }
                out.push(deliver(bytes));
            }
            Some(Fault::Duplicated) => {
                out.push(deliver(unit.to_vec()));
                out.push(deliver(unit.to_vec()));
            }
            Some(Fault::Delayed) => {
                self.log.push(Record { unit: index, fault });
                self.held = Some(deliver(unit.to_vec()));
                return;
            }
            Some(Fault::Truncated { len }) => {
                out.push(deliver(unit.get(..*len).unwrap_or(&[]).to_vec()))
            }
        }
        self.log.push(Record { unit: index, fault });
        if let Some(held) = self.held.take() {
            out.push(held);
        }
    }

    /// Delivers a unit still held back for reordering.
    pub fn finish(&mut self, out: &mut Vec<Delivered>) {
        if let Some(held) = self.held.take() {
            out.push(held);
        }
    }

    /// Pushes every unit and finishes.
    pub fn run<B: AsRef<[u8]>>(&mut self, units: impl IntoIterator<Item = B>) -> Vec<Delivered> {
        let mut out = Vec::new();
        for unit in units {
            self.push(unit.as_ref(), &mut out);
        }
        self.finish(&mut out);
        out
    }

    /// What happened to each unit, in push order.
    pub fn log(&self) -> &[Record] {
        &self.log
    }

    /// The injector's generator, for test decisions that should follow the same seed
    /// (e.g. chunk sizes).
    pub fn rng(&mut self) -> &mut XorShift64 {
        &mut self.rng
    }

    fn pick(&mut self, len: usize) -> Option<Fault> {
        let c = self.config;
        let r = self.rng.unit();
        let bands = [c.drop, c.flip, c.duplicate, c.reorder, c.truncate];
        let mut edge = 0.0;
        let band = bands.iter().position(|p| {
            edge += p;
            r < edge
        });
        match band {
            Some(0) => Some(Fault::Dropped),
            Some(1) if len > 0 => {
                let count = 1 + self.rng.below(3.min(len * 8));
                let mut bits: Vec<usize> = Vec::with_capacity(count);
                while bits.len() < count {
                    let bit = self.rng.below(len * 8);
                    if !bits.contains(&bit) {
                        bits.push(bit);
                    }
                }
                Some(Fault::Flipped { bits })
            }
            Some(2) => Some(Fault::Duplicated),
            // One unit held back at a time; a second one in a row goes through.
            Some(3) if self.held.is_none() => Some(Fault::Delayed),
            Some(4) if len > 0 => Some(Fault::Truncated {
                len: self.rng.below(len),
            }),
            _ => None,
        }
    }
}

/// An `embedded_io::Write` sink that keeps what it is given, taking `1..=max_chunk`
/// bytes (random) per write.
#[derive(Debug, Clone)]
pub struct TrickleSink {
    pub data: Vec<u8>,
    rng: XorShift64,
    max_chunk: usize,
}

impl TrickleSink {
    pub fn new(seed: u64, max_chunk: usize) -> Self {
        TrickleSink {
            data: Vec::new(),
            rng: XorShift64::new(seed),
            max_chunk: max_chunk.max(1),
        }
    }
}

impl embedded_io::ErrorType for TrickleSink {
    type Error = core::convert::Infallible;
}

impl embedded_io::Write for TrickleSink {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        let n = (1 + self.rng.below(self.max_chunk)).min(buf.len());
        self.data.extend_from_slice(buf.get(..n).unwrap_or(&[]));
        Ok(n)
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_and_recorded() {
        let config = FaultConfig {
            drop: 0.1,
            flip: 0.1,
            duplicate: 0.1,
            reorder: 0.1,
            truncate: 0.1,
        };
        let units: Vec<Vec<u8>> = (0..500u32).map(|i| i.to_le_bytes().repeat(4)).collect();
        let a = FaultInjector::new(7, config).run(&units);
        let mut injector = FaultInjector::new(7, config);
        let b = injector.run(&units);
        assert_eq!(a, b);
        assert_eq!(injector.log().len(), units.len());
        for record in injector.log() {
            let copies: Vec<&Delivered> = b.iter().filter(|d| d.unit == record.unit).collect();
            let intact = copies.iter().filter(|d| d.intact).count();
            match &record.fault {
                None | Some(Fault::Delayed) => assert_eq!((copies.len(), intact), (1, 1)),
                Some(Fault::Dropped) => assert_eq!(copies.len(), 0),
                Some(Fault::Duplicated) => assert_eq!((copies.len(), intact), (2, 2)),
                Some(Fault::Flipped { bits }) => {
                    assert_eq!((copies.len(), intact), (1, 0));
                    assert!((1..=3).contains(&bits.len()));
                }
                Some(Fault::Truncated { len }) => {
                    assert_eq!((copies.len(), intact), (1, 0));
                    assert_eq!(copies[0].bytes.len(), *len);
                }
            }
        }
        // Every kind of fault happened.
        for probe in [Fault::Dropped, Fault::Duplicated, Fault::Delayed] {
            assert!(injector
                .log()
                .iter()
                .any(|r| r.fault.as_ref() == Some(&probe)));
        }
        // A delayed unit comes out after the next one.
        let delayed = injector
            .log()
            .iter()
            .position(|r| r.fault == Some(Fault::Delayed))
            .unwrap_or(0);
        let at = b.iter().position(|d| d.unit == delayed).unwrap_or(0);
        assert!(b[..at].iter().any(|d| d.unit > delayed));
    }

    #[test]
    fn trickle_sink_short_writes() {
        use embedded_io::Write;
        let mut sink = TrickleSink::new(3, 4);
        let mut rest: &[u8] = &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10];
        let mut calls = 0;
        while !rest.is_empty() {
            let Ok(n) = sink.write(rest);
            assert!((1..=4).contains(&n));
            rest = &rest[n..];
            calls += 1;
        }
        assert!(calls >= 3);
        assert_eq!(sink.data, [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]);
    }
}
