//! UDP transport (`PROTOCOL.md`, "UDP"): one packet per datagram, no framing.
//!
//! [`UdpLink`] sends from a non-blocking socket connected to one receiver. A send never
//! blocks and never panics: when the socket buffer is full the packet is dropped
//! ([`UdpSendError::WouldBlock`]); when the receiver is not listening the kernel reports
//! the ICMP error on a later send ([`UdpSendError::Io`], `ConnectionRefused`) and that
//! packet is dropped. Either way the sequence counter has advanced, the receiver sees a
//! gap, and the next send is tried afresh: a caller in the frame loop logs (rate
//! limited) and goes on. There is no retransmission; a pose is stale by the next frame.
//!
//! [`UdpReceiver`] reads datagrams into a fixed buffer and books them in [`LinkStats`].

use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

use crate::clock::monotonic_now_ns;
use super::secure::{Opener, Rejected, SealError, Sealer, MAX_SEALED_LEN};
use super::stats::{Accepted, LinkStats};
use super::wire::{DecodeError, Message, Repr, SequenceCounter, MAX_PACKET_LEN};

/// Why a UDP link or receiver could not be opened.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UdpOpenError {
    #[error("udp: cannot resolve address `{addr}`, expected host:port: {source}")]
    Resolve { addr: String, source: io::Error },
    #[error("udp: address `{addr}` resolves to nothing, expected host:port")]
    NoAddress { addr: String },
    #[error("udp: cannot bind {addr}: {source}")]
    Bind { addr: SocketAddr, source: io::Error },
    #[error("udp: cannot set up the socket for {addr}: {source}")]
    Configure { addr: SocketAddr, source: io::Error },
}

/// Why one packet was not sent. The packet is dropped; the link stays usable.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UdpSendError {
    #[error("udp link: socket buffer full, packet {sequence} to {peer} dropped")]
    WouldBlock { sequence: u32, peer: SocketAddr },
    #[error("udp link: sending packet {sequence} to {peer} failed: {source}")]
    Io {
        sequence: u32,
        peer: SocketAddr,
        source: io::Error,
    },
    #[error("udp link: sent {sent} of {len} bytes of packet {sequence} to {peer}")]
    Short {
        sequence: u32,
        peer: SocketAddr,
        sent: usize,
        len: usize,
    },
    #[error("udp link: packet {sequence} not sent: {source}")]
    Invalid { sequence: u32, source: DecodeError },
    #[error("udp link: packet {sequence} not sealed: {source}")]
    Seal { sequence: u32, source: SealError },
}

/// Why a receive failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UdpRecvError {
    #[error("udp receiver on {local}: {source}")]
    Io {
        local: SocketAddr,
        source: io::Error,
    },
    /// Counted in the receiver's `LinkStats` (`corrupt` or `unknown_kind`).
    #[error("udp receiver on {local}: datagram of {len} bytes from {from}: {source}")]
    Decode {
        local: SocketAddr,
        from: SocketAddr,
        len: usize,
        source: DecodeError,
    },
    /// Refused by the secure envelope (counted in [`UdpReceiver::secure_counts`]).
    #[error("udp receiver on {local}: datagram of {len} bytes from {from} dropped: {reason}")]
    Rejected {
        local: SocketAddr,
        from: SocketAddr,
        len: usize,
        reason: Rejected,
    },
}

fn resolve(addr: &str) -> Result<SocketAddr, UdpOpenError> {
    addr.to_socket_addrs()
        .map_err(|source| UdpOpenError::Resolve {
            addr: addr.to_owned(),
            source,
        })?
        .next()
        .ok_or_else(|| UdpOpenError::NoAddress {
            addr: addr.to_owned(),
        })
}

fn bind(addr: SocketAddr) -> Result<UdpSocket, UdpOpenError> {
    UdpSocket::bind(addr).map_err(|source| UdpOpenError::Bind { addr, source })
}

/// Counters of a [`UdpLink`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UdpSendStats {
    pub sent: u64,
    pub dropped: u64,
}

/// The sending end: one receiver, non-blocking, one packet per datagram.
pub struct UdpLink {
    socket: UdpSocket,
    peer: SocketAddr,
    buf: [u8; MAX_PACKET_LEN],
    sealed: [u8; MAX_SEALED_LEN],
    sealer: Option<Sealer>,
    sequence: SequenceCounter,
    stats: UdpSendStats,
}

impl UdpLink {
    /// Binds an ephemeral local port of `peer`'s family and connects it to `peer`
    /// (`host:port`). Sequence numbers start at 0.
    pub fn connect(peer: &str) -> Result<UdpLink, UdpOpenError> {
        let peer = resolve(peer)?;
        let local: SocketAddr = if peer.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            ([0u16; 8], 0).into()
        };
        let socket = bind(local)?;
        socket
            .connect(peer)
            .map_err(|source| UdpOpenError::Configure { addr: peer, source })?;
        socket
            .set_nonblocking(true)
            .map_err(|source| UdpOpenError::Configure { addr: peer, source })?;
        Ok(UdpLink {
            socket,
            peer,
            buf: [0; MAX_PACKET_LEN],
            sealed: [0; MAX_SEALED_LEN],
            sealer: None,
            sequence: SequenceCounter::default(),
            stats: UdpSendStats::default(),
        })
    }

    /// Seals every packet from now on (`link::secure`, `PROTOCOL.md` "Secure envelope").
    pub fn with_sealer(mut self, sealer: Sealer) -> UdpLink {
        self.sealer = Some(sealer);
        self
    }

    /// Whether packets leave sealed.
    pub fn is_sealed(&self) -> bool {
        self.sealer.is_some()
    }

    /// Stamps `message` with the next sequence number and sends it; returns the number
    /// used. The counter advances whether or not the send succeeds.
    pub fn send(&mut self, ts_emit_ns: u64, message: &Message) -> Result<u32, UdpSendError> {
        let repr = self.sequence.stamp(ts_emit_ns, message);
        self.send_repr(&repr)?;
        Ok(repr.sequence)
    }

    /// Sends `repr` with its own sequence number (the counter is untouched).
    pub fn send_repr(&mut self, repr: &Repr) -> Result<(), UdpSendError> {
        let sequence = repr.sequence;
        if let Err(source) = repr.check_values() {
            self.stats.dropped += 1;
            return Err(UdpSendError::Invalid { sequence, source });
        }
        let len = repr.write_to(&mut self.buf).len();
        let packet = self.buf.get(..len).unwrap_or(&[]);
        let datagram = match &mut self.sealer {
            None => packet,
            Some(sealer) => match sealer.seal(packet, &mut self.sealed) {
                Ok(sealed) => sealed,
                Err(source) => {
                    self.stats.dropped += 1;
                    return Err(UdpSendError::Seal { sequence, source });
                }
            },
        };
        let result = send_datagram(&self.socket, self.peer, sequence, datagram);
        match result {
            Ok(()) => self.stats.sent += 1,
            Err(_) => self.stats.dropped += 1,
        }
        result
    }

    /// Sends raw bytes as one datagram (tests, relays). `sequence` is only for the error.
    pub fn send_raw(&mut self, sequence: u32, datagram: &[u8]) -> Result<(), UdpSendError> {
        send_datagram(&self.socket, self.peer, sequence, datagram)
    }

    pub fn peer(&self) -> SocketAddr {
        self.peer
    }
    /// The sequence number the next `send` will use.
    pub fn next_sequence(&self) -> u32 {
        self.sequence.peek()
    }
    pub fn stats(&self) -> UdpSendStats {
        self.stats
    }
}

fn send_datagram(
    socket: &UdpSocket,
    peer: SocketAddr,
    sequence: u32,
    datagram: &[u8],
) -> Result<(), UdpSendError> {
    match socket.send(datagram) {
        Ok(sent) if sent == datagram.len() => Ok(()),
        Ok(sent) => Err(UdpSendError::Short {
            sequence,
            peer,
            sent,
            len: datagram.len(),
        }),
        Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
            Err(UdpSendError::WouldBlock { sequence, peer })
        }
        Err(source) => Err(UdpSendError::Io {
            sequence,
            peer,
            source,
        }),
    }
}

/// The receiving end: one socket, any number of senders (their sequence numbers share
/// one [`LinkStats`]: run one receiver per sender).
pub struct UdpReceiver {
    socket: UdpSocket,
    local: SocketAddr,
    /// One byte more than any sealed packet, so an oversized datagram is seen as such.
    buf: [u8; MAX_SEALED_LEN + 1],
    opened: [u8; MAX_PACKET_LEN],
    opener: Option<Opener>,
    timeout: Option<Duration>,
    stats: LinkStats,
}

impl UdpReceiver {
    /// Binds `addr` (`host:port`; port 0 picks a free one, see [`UdpReceiver::local_addr`]).
    pub fn bind(addr: &str) -> Result<UdpReceiver, UdpOpenError> {
        let addr = resolve(addr)?;
        let socket = bind(addr)?;
        let local = socket
            .local_addr()
            .map_err(|source| UdpOpenError::Configure { addr, source })?;
        Ok(UdpReceiver {
            socket,
            local,
            buf: [0; MAX_SEALED_LEN + 1],
            opened: [0; MAX_PACKET_LEN],
            opener: None,
            timeout: None,
            stats: LinkStats::new(),
        })
    }

    /// Accepts sealed packets only (`link::secure`): plaintext, forged, replayed and
    /// stale-boot datagrams are dropped and counted by reason.
    pub fn with_opener(mut self, opener: Opener) -> UdpReceiver {
        self.opener = Some(opener);
        self
    }

    /// The secure envelope's counts by reason (`None` on a plaintext receiver).
    pub fn secure_counts(&self) -> Option<&super::secure::DropCounts> {
        self.opener.as_ref().map(|o| o.counts())
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Waits up to `timeout` (`None`: forever; at least 1 µs) for one datagram and books
    /// it. `Ok(None)` on timeout. A datagram that does not decode is counted in the stats
    /// and returned as [`UdpRecvError::Decode`]; the receiver stays usable.
    pub fn recv(&mut self, timeout: Option<Duration>) -> Result<Option<Accepted>, UdpRecvError> {
        let timeout = timeout.map(|t| t.max(Duration::from_micros(1)));
        if timeout != self.timeout {
            self.socket
                .set_read_timeout(timeout)
                .map_err(|source| UdpRecvError::Io {
                    local: self.local,
                    source,
                })?;
            self.timeout = timeout;
        }
        // One byte more than the largest packet this receiver takes, so an oversized
        // datagram is seen as such (a plaintext receiver: 753 bytes, PROTOCOL.md "UDP").
        let limit = if self.opener.is_some() { MAX_SEALED_LEN + 1 } else { MAX_PACKET_LEN + 1 };
        let (len, from) = match self.socket.recv_from(&mut self.buf[..limit]) {
            Ok(got) => got,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                return Ok(None)
            }
            Err(source) => {
                return Err(UdpRecvError::Io {
                    local: self.local,
                    source,
                })
            }
        };
        let now_ns = monotonic_now_ns();
        let mut datagram = self.buf.get(..len).unwrap_or(&[]);
        if let Some(opener) = &mut self.opener {
            match opener.open(datagram, &mut self.opened, now_ns) {
                Ok(opened) => {
                    if opened.new_boot {
                        // An authenticated new boot: the sender restarted, its sequence
                        // numbers start over (not guessed from the numbers themselves).
                        self.stats.new_session();
                    }
                    datagram = opened.packet;
                }
                Err(reason) => {
                    return Err(UdpRecvError::Rejected {
                        local: self.local,
                        from,
                        len,
                        reason,
                    })
                }
            }
        }
        match self.stats.ingest(datagram, now_ns) {
            Ok(accepted) => Ok(Some(accepted)),
            Err(source) => Err(UdpRecvError::Decode {
                local: self.local,
                from,
                len,
                source,
            }),
        }
    }

    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }
}
