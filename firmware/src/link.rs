//! The daemon's side of the joints link: UDP datagrams or COBS frames on a byte link.
//!
//! `--link udp:<host>:<port>` sends one packet per datagram (never blocks; a full socket
//! buffer drops the packet and counts it). `--link serial:<path>[@baud]` writes COBS
//! frames: to a UART through `linux-embedded-hal`'s `Serial` (any `embedded_hal_nb`
//! serial writer, adapted to `embedded_io::Write` here), or, for a path that is not a
//! tty (a qemu chardev file, a FIFO), straight to the file. `--link vmc:<host>:<port>` and
//! `--link vrchat:<host>:<port>` drive avatar apps over OSC (`f2m_runtime::link::osc`,
//! `docs/interop.md`): loopback only unless `allow_remote_osc = true` in the config.

use std::io::Write as _;
use std::path::PathBuf;

use f2m_runtime::link::osc::{OscLink, OscOpenError, OscOptions, OscProtocol, OscSendError};
use f2m_runtime::link::{
    BootId, FramedWriter, LinkError, Message, Sealer, TrackingState, UdpLink, UdpOpenError, UdpSendError,
};

use crate::config::Security;

/// The `--link` argument.
#[derive(Clone, Debug, PartialEq)]
pub enum LinkSpec {
    Udp { peer: String },
    Serial { path: PathBuf, baud: u32 },
    /// An avatar app over OSC: VMC or VRChat's trackers.
    Osc { protocol: OscProtocol, peer: String },
}

impl LinkSpec {
    /// Whether the link goes to an avatar app (where the filter is on by default).
    pub fn is_osc(&self) -> bool {
        matches!(self, LinkSpec::Osc { .. })
    }
}

impl std::str::FromStr for LinkSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(p) = s.strip_prefix("udp:") {
            if p.rsplit_once(':').is_none_or(|(_, port)| port.parse::<u16>().is_err()) {
                return Err(format!("--link `{s}`: expected `udp:<host>:<port>`"));
            }
            Ok(LinkSpec::Udp { peer: p.to_string() })
        } else if let Some((protocol, p)) = s
            .strip_prefix("vmc:")
            .map(|p| (OscProtocol::Vmc, p))
            .or_else(|| s.strip_prefix("vrchat:").map(|p| (OscProtocol::VrChat, p)))
        {
            if p.rsplit_once(':').is_none_or(|(h, port)| h.is_empty() || port.parse::<u16>().is_err()) {
                return Err(format!("--link `{s}`: expected `{}:<host>:<port>`", protocol.name()));
            }
            Ok(LinkSpec::Osc { protocol, peer: p.to_string() })
        } else if let Some(p) = s.strip_prefix("serial:") {
            let (path, baud) = match p.rsplit_once('@') {
                Some((path, b)) => (
                    path,
                    b.parse::<u32>()
                        .map_err(|_| format!("--link `{s}`: baud `{b}` is not a number"))?,
                ),
                None => (p, 115_200),
            };
            if path.is_empty() {
                return Err(format!("--link `{s}`: expected `serial:<path>[@baud]`"));
            }
            Ok(LinkSpec::Serial { path: PathBuf::from(path), baud })
        } else {
            Err(format!(
                "--link `{s}`: expected `udp:<host>:<port>`, `serial:<path>[@baud]`, `vmc:<host>:<port>` or `vrchat:<host>:<port>`"
            ))
        }
    }
}

/// `std::io::Write` seen as `embedded_io::Write`.
pub struct StdWrite<W>(pub W);

#[derive(Debug)]
pub struct IoError(pub std::io::Error);

impl embedded_io::Error for IoError {
    fn kind(&self) -> embedded_io::ErrorKind {
        match self.0.kind() {
            std::io::ErrorKind::Interrupted => embedded_io::ErrorKind::Interrupted,
            std::io::ErrorKind::TimedOut => embedded_io::ErrorKind::TimedOut,
            std::io::ErrorKind::BrokenPipe => embedded_io::ErrorKind::BrokenPipe,
            _ => embedded_io::ErrorKind::Other,
        }
    }
}

impl<W: std::io::Write> embedded_io::ErrorType for StdWrite<W> {
    type Error = IoError;
}

impl<W: std::io::Write> embedded_io::Write for StdWrite<W> {
    fn write(&mut self, buf: &[u8]) -> Result<usize, IoError> {
        self.0.write(buf).map_err(IoError)
    }
    fn flush(&mut self) -> Result<(), IoError> {
        self.0.flush().map_err(IoError)
    }
}

/// An `embedded_hal_nb` serial writer (`linux_embedded_hal::Serial`) as
/// `embedded_io::Write`: each byte is written with `linux_embedded_hal::nb::block!`.
pub struct NbSerial<S>(pub S);

#[derive(Debug)]
pub struct NbError(#[allow(dead_code)] pub String);

impl embedded_io::Error for NbError {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::Other
    }
}

impl<S: embedded_hal_nb::serial::Write<u8>> embedded_io::ErrorType for NbSerial<S> {
    type Error = NbError;
}

impl<S: embedded_hal_nb::serial::Write<u8>> embedded_io::Write for NbSerial<S> {
    fn write(&mut self, buf: &[u8]) -> Result<usize, NbError> {
        for &b in buf {
            linux_embedded_hal::nb::block!(self.0.write(b)).map_err(|e| NbError(format!("{e:?}")))?;
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), NbError> {
        linux_embedded_hal::nb::block!(self.0.flush()).map_err(|e| NbError(format!("{e:?}")))
    }
}

/// Why the link could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("link key: the OS random source failed: {0}")]
    Random(f2m_runtime::link::secure::RandomError),
    #[error("a link key cannot seal an OSC link")]
    SealedOsc,
    #[error(transparent)]
    Osc(#[from] OscOpenError),
    #[error(transparent)]
    Udp(#[from] UdpOpenError),
    #[error("{}: cannot open the serial port at {baud} baud: {source}", path.display())]
    Serial { path: PathBuf, baud: u32, source: linux_embedded_hal::serialport::Error },
    #[error("{}: cannot open the byte link: {source}", path.display())]
    File { path: PathBuf, source: std::io::Error },
}

/// Why a message (or the final flush) did not get out. The daemon counts these; none is
/// fatal while it runs.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    #[error(transparent)]
    Udp(#[from] UdpSendError),
    #[error("{0:?}")]
    File(LinkError<IoError>),
    #[error("{0:?}")]
    Uart(LinkError<NbError>),
    #[error(transparent)]
    Osc(#[from] OscSendError),
    #[error("{0}")]
    Sync(std::io::Error),
}

pub enum Link {
    Udp(UdpLink),
    File(FramedWriter<StdWrite<std::fs::File>>),
    Uart(FramedWriter<NbSerial<linux_embedded_hal::Serial>>),
    /// `origin_ns`: the monotonic time the link opened (VMC's `/VMC/Ext/T` counts from it).
    Osc { link: OscLink, origin_ns: u64 },
}

fn is_tty(path: &std::path::Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::metadata(path).map(|m| m.file_type().is_char_device()).unwrap_or(false)
        && path.to_str().is_some_and(|p| p.starts_with("/dev/tty") || p.starts_with("/dev/serial"))
}

impl Link {
    pub fn open(spec: &LinkSpec, osc: OscOptions, security: &Security) -> Result<Link, OpenError> {
        // A fresh boot id per start: the nonce of every sealed packet is boot id + counter.
        let sealer = match security {
            Security::Sealed { key, .. } => Some(Sealer::new(
                key,
                BootId::generate().map_err(OpenError::Random)?,
            )),
            Security::Plaintext => None,
        };
        Self::open_sealed(spec, osc, sealer)
    }

    fn open_sealed(spec: &LinkSpec, osc: OscOptions, sealer: Option<Sealer>) -> Result<Link, OpenError> {
        if sealer.is_some() && matches!(spec, LinkSpec::Osc { .. }) {
            return Err(OpenError::SealedOsc);
        }
        match spec {
            LinkSpec::Osc { protocol, peer } => OscLink::connect(*protocol, peer, osc)
                .map(|link| Link::Osc { link, origin_ns: f2m_runtime::clock::monotonic_now_ns() })
                .map_err(OpenError::from),
            LinkSpec::Udp { peer } => UdpLink::connect(peer)
                .map(|u| {
                    Link::Udp(match sealer {
                        Some(k) => u.with_sealer(k),
                        None => u,
                    })
                })
                .map_err(OpenError::from),
            LinkSpec::Serial { path, baud } if is_tty(path) => {
                let s = linux_embedded_hal::Serial::open(path.display().to_string(), *baud)
                    .map_err(|source| OpenError::Serial { path: path.clone(), baud: *baud, source })?;
                let w = FramedWriter::new(NbSerial(s));
                Ok(Link::Uart(match sealer {
                    Some(k) => w.with_sealer(k),
                    None => w,
                }))
            }
            LinkSpec::Serial { path, .. } => {
                let f = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)
                    .map_err(|source| OpenError::File { path: path.clone(), source })?;
                let w = FramedWriter::new(StdWrite(f));
                Ok(Link::File(match sealer {
                    Some(k) => w.with_sealer(k),
                    None => w,
                }))
            }
        }
    }

    /// Send one message stamped `ts_emit_ns`. Errors are returned for the caller to
    /// count; a dropped datagram is not fatal.
    pub fn send(&mut self, ts_emit_ns: u64, m: &Message) -> Result<u32, SendError> {
        match self {
            Link::Udp(u) => Ok(u.send(ts_emit_ns, m)?),
            Link::File(w) => w.send(ts_emit_ns, m).map_err(SendError::File),
            Link::Uart(w) => w.send(ts_emit_ns, m).map_err(SendError::Uart),
            Link::Osc { link, origin_ns } => {
                let time_s = ts_emit_ns.saturating_sub(*origin_ns) as f32 * 1e-9;
                let sent = match m {
                    Message::Pose(p) => link.send_pose(p, time_s),
                    Message::Status(st) => link.send_status(st.state == TrackingState::Tracking, time_s),
                    // Avatar apps have no liveness message of their own.
                    Message::Heartbeat(_) => Ok(0),
                };
                Ok(sent.map(|n| n as u32)?)
            }
        }
    }

    /// Push everything handed to the link out (on shutdown).
    pub fn flush(&mut self) -> Result<(), SendError> {
        match self {
            Link::Udp(_) | Link::Osc { .. } => Ok(()),
            Link::File(w) => {
                w.flush().map_err(SendError::File)?;
                w.inner_mut().0.sync_all().map_err(SendError::Sync)
            }
            Link::Uart(w) => w.flush().map_err(SendError::Uart),
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = self.flush();
        if let Link::File(w) = self {
            let _ = w.inner_mut().0.flush();
        }
    }
}
