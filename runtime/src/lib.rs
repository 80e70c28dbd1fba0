//! Fish2Mesh edge runtime.
//!
//! The layers, bottom up (see `ARCHITECTURE.md` at the workspace root):
//!
//! - [`lens`]: fisheye camera models (equidistant, Kannala-Brandt, OCamCalib) and
//!   calibration files. `no_std`.
//! - [`remap`]: the fisheye -> equirectangular lookup table (paper eqs. 1-4) and its
//!   per-frame application. Table building is `no_std`; frame decoding needs `std`.
//! - [`epe`]: the Egocentric Position Embedding index table (paper eqs. 5-6). `no_std`.
//! - [`table`]: the versioned, checksummed container in which tables are stored in flash.
//! - Leaves that every layer may use: [`hash`] (FNV-1a 64: fingerprints, model ids),
//!   [`checksum`] (the CRC-32 of every container) and `clock` (`std`: the timestamp clock).
//! - [`smpl`]: rotation helpers, the compact joint decoder (`no_std`, no allocation) and
//!   full-mesh linear blend skinning (`std`).
//! - [`link`]: the joints packet (`Packet`/`Repr`) and COBS byte framing. `no_std`; the
//!   avatar-app links (VMC and VRChat over OSC) need `std`.
//! - [`filter`]: the One Euro filter on joints and rotations. `no_std`, no allocation.
//! - [`frame`]: pixel formats (YUYV, GREY, RGB24, MJPEG) and their conversion to RGB8.
//! - [`recording`]: the crash-safe recording format (`std`).
//! - [`signing`]: detached Ed25519 signatures over the artefacts the device trusts (`std`).
//! - [`model`] and [`pipeline`]: tract inference and the end-to-end frame -> pose path
//!   (feature `model`).
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_op_in_unsafe_fn)]

pub mod checksum;
pub mod epe;
pub mod filter;
pub mod frame;
pub mod hash;
pub mod lens;
pub mod link;
pub mod remap;
pub mod smpl;
pub mod table;

#[cfg(feature = "std")]
pub mod clock;
#[cfg(feature = "std")]
pub mod config_file;
#[cfg(feature = "std")]
pub mod metrics;
#[cfg(feature = "std")]
pub mod recording;
#[cfg(feature = "std")]
pub mod signing;
#[cfg(feature = "std")]
pub mod fuzzing;
#[cfg(feature = "std")]
pub mod handoff;
#[cfg(feature = "capture")]
pub mod capture;

#[cfg(feature = "model")]
pub mod infer;
#[cfg(feature = "model")]
pub mod model;
#[cfg(feature = "model")]
pub mod pipeline;
