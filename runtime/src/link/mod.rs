//! The joints link: what the headset sends, and how it reaches a receiver.
//!
//! Layers, bottom up (byte layouts, clocks and versioning rules: `PROTOCOL.md` at the
//! workspace root, which is the contract; this module implements it):
//!
//! - [`wire`]: the packet. A checked view [`Packet`] over caller-owned bytes and the parsed
//!   value [`Repr`] (`parse` / `emit` / `buffer_len`). Little-endian, magic `"FM"`,
//!   version [`VERSION`], CRC-32/ISO-HDLC last. Kinds: [`LinkPose`] (24 joints in the head
//!   frame, optional rotations and betas), [`Heartbeat`], [`Status`]. `no_std`.
//! - [`framing`]: COBS framing with a `0x00` delimiter for byte links (UART, a qemu
//!   serial port): [`FramedWriter`] over any `embedded_io::Write` and the streaming
//!   [`FrameDecoder`]. `no_std`.
//! - [`secure`]: the secure envelope: XChaCha20-Poly1305 under a pre-shared key, a
//!   per-boot nonce, a replay window and boot ordering on the receiver, every drop counted
//!   by reason. `no_std`.
//! - [`stats`]: [`LinkStats`], the receiver's book-keeping (gaps, reordering, duplicates,
//!   corrupt packets, latency) from sequence numbers and timestamps. `no_std`.
//! - `udp` (`std`): one packet per datagram, [`UdpLink`] (never blocks) and
//!   [`UdpReceiver`]; `clock` (`std`): the protocol's timestamp clock (the leaf module
//!   `crate::clock`, re-exported).
//! - [`avatar`]: the pose in Unity's frame, Humanoid bones (local rotations and offsets)
//!   and VRChat tracker parts. `no_std`.
//! - `osc` (`std`): the VMC and VRChat OSC links over UDP (`rosc`), loopback only unless
//!   allowed, encoding into reused buffers.
//! - `fault` (`std`, for tests): a seeded [`fault::FaultInjector`] that drops, flips,
//!   duplicates, reorders and truncates packets or frames.
//!
//! Every buffer is fixed-size and owned by the caller or by the link value: nothing here
//! allocates per packet. Capacities are the consts [`MAX_PACKET_LEN`] and
//! [`MAX_FRAME_LEN`].

pub mod avatar;
pub mod framing;
pub mod secure;
pub mod stats;
pub mod wire;

#[cfg(feature = "std")]
pub mod osc;

/// The timestamp clock, a leaf module of its own ([`crate::clock`]); here for the paths
/// that name it `link::clock`.
#[cfg(feature = "std")]
pub use crate::clock;
#[cfg(feature = "std")]
pub mod fault;
#[cfg(feature = "std")]
pub mod udp;

pub use framing::{FrameDecoder, FramingError, FrameStats, FramedWriter, LinkError, MAX_FRAME_LEN};
pub use stats::{Accepted, Arrival, LatencyStats, LinkStats};
pub use wire::{
    DecodeError, Heartbeat, Kind, Message, Packet, LinkPose, Repr, SequenceCounter, Status,
    TrackingState, BETA_COUNT, CONFIDENCE_UNKNOWN, FLAG_BETAS, FLAG_IN_VIEW, FLAG_ROTATIONS,
    JOINT_COUNT, MAGIC, NUM_JOINTS, MAX_PACKET_LEN, VERSION,
};

#[cfg(feature = "std")]
pub use udp::{UdpLink, UdpOpenError, UdpReceiver, UdpRecvError, UdpSendError};
pub use secure::{BootId, DropCounts, LinkKey, Opener, Rejected, Sealer, MAX_SEALED_LEN, SECURE_OVERHEAD};
