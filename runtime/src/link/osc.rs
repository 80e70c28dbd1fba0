//! The avatar-app links: VMC and VRChat's OSC trackers, OSC 1.0 over UDP (`rosc`).
//!
//! Contract (`docs/interop.md`):
//! - VMC (`vmc:HOST:PORT`, Marionettes listen on 39539): one OSC bundle per pose with
//!   `/VMC/Ext/OK` (loaded 1, calibration state 3 "calibrated", calibration mode 0
//!   "normal", tracking status 1), `/VMC/Ext/T` (seconds), `/VMC/Ext/Root/Pos` ("root": the
//!   head frame, mirrored into Unity's frame, placed `root_height_m` above the
//!   Marionette's origin, unrotated) and one `/VMC/Ext/Bone/Pos` per mapped Humanoid bone
//!   ([`avatar::VMC_BONES`]): local position (offset from the parent, metres) and local
//!   rotation, Unity's left-handed Y-up frame. A status without tracking sends a bundle of
//!   `/VMC/Ext/OK` with tracking status 0 and `/VMC/Ext/T`.
//! - VRChat (`vrchat:HOST:PORT`, VRChat listens on 9000): per pose one message each for
//!   `/tracking/trackers/head/position|rotation` (the head frame's origin and axes: the
//!   origin, no rotation) and `/tracking/trackers/N/position|rotation` for every tracker of
//!   the [`TrackerMap`]: world = the head frame mirrored into Unity's frame, metres,
//!   rotations as Unity Euler angles in degrees (`x, y, z`, applied z, x, y).
//! - OSC is plaintext and unauthenticated by the ecosystem's design: [`OscLink::connect`]
//!   refuses an address that is not loopback unless `allow_remote` is set.
//! - No allocation per pose: the messages are built once, their float arguments are
//!   overwritten in place, and each is encoded into one reused buffer.

use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};

use glam::{Quat, Vec3};
use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};

use super::avatar::{self, AvatarError, TrackerMap, UnityPose};
use super::wire::LinkPose;

/// Which avatar protocol a link speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OscProtocol {
    Vmc,
    VrChat,
}

impl OscProtocol {
    pub const fn name(self) -> &'static str {
        match self {
            OscProtocol::Vmc => "vmc",
            OscProtocol::VrChat => "vrchat",
        }
    }
}

/// Options of an OSC link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OscOptions {
    /// Allow a destination that is not a loopback address (OSC has no encryption).
    pub allow_remote: bool,
    /// VRChat: which tracker number each body part is sent as.
    pub trackers: TrackerMap,
    /// VMC: height of the head frame's origin above the Marionette's origin, metres.
    pub root_height_m: f32,
}

impl Default for OscOptions {
    fn default() -> Self {
        OscOptions { allow_remote: false, trackers: TrackerMap::DEFAULT, root_height_m: 1.6 }
    }
}

/// Why an OSC link could not be opened.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OscOpenError {
    #[error("{protocol} link: cannot resolve `{addr}`, expected host:port: {source}")]
    Resolve { protocol: &'static str, addr: String, source: io::Error },
    #[error("{protocol} link: `{addr}` resolves to nothing, expected host:port")]
    NoAddress { protocol: &'static str, addr: String },
    #[error("{protocol} link: `{addr}` is {resolved}, not a loopback address; OSC is plaintext and unauthenticated, so non-loopback destinations need `allow_remote_osc = true` in the config (fish2meshd) or --allow-remote-osc (f2m)")]
    NotLoopback { protocol: &'static str, addr: String, resolved: SocketAddr },
    #[error("{protocol} link: cannot set up a socket for {peer}: {source}")]
    Socket { protocol: &'static str, peer: SocketAddr, source: io::Error },
}

/// Why one pose was not sent. Nothing is retried; the link stays usable.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OscSendError {
    #[error(transparent)]
    Pose(#[from] AvatarError),
    #[error("osc link: socket buffer full, message to {peer} dropped")]
    WouldBlock { peer: SocketAddr },
    #[error("osc link: sending to {peer} failed: {source}")]
    Io { peer: SocketAddr, source: io::Error },
}

const VMC_FIXED: usize = 3; // OK, T, Root/Pos; the bones follow.
/// Capacity of the encode buffer: a VMC bundle is about 1.6 KiB.
const BUF_CAPACITY: usize = 4096;

fn floats(n: usize) -> Vec<OscType> {
    vec![OscType::Float(0.0); n]
}

fn message(addr: &str, args: Vec<OscType>) -> OscMessage {
    OscMessage { addr: addr.to_string(), args }
}

/// Overwrites the float arguments from `start` on (arguments of other types are skipped
/// over, never changed).
fn set_floats(msg: &mut OscMessage, start: usize, values: &[f32]) {
    for (arg, v) in msg.args.iter_mut().skip(start).zip(values) {
        if let OscType::Float(f) = arg {
            *f = *v;
        }
    }
}

fn pos_rot(p: Vec3, q: Quat) -> [f32; 7] {
    [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
}

/// The encoder of one protocol: prebuilt messages and one output buffer.
pub struct OscEncoder {
    protocol: OscProtocol,
    options: OscOptions,
    /// VMC: one bundle. VRChat: one message per element.
    packets: Vec<OscPacket>,
    /// VRChat: the SMPL joint of each tracker message pair after the head's.
    tracker_joints: Vec<usize>,
    unity: UnityPose,
    buf: Vec<u8>,
    /// Byte ranges of the encoded datagrams in `buf`.
    datagrams: Vec<(usize, usize)>,
}

impl OscEncoder {
    pub fn new(protocol: OscProtocol, options: OscOptions) -> OscEncoder {
        let (packets, tracker_joints) = match protocol {
            OscProtocol::Vmc => {
                let mut content = vec![
                    OscPacket::Message(message(
                        "/VMC/Ext/OK",
                        vec![OscType::Int(1), OscType::Int(3), OscType::Int(0), OscType::Int(1)],
                    )),
                    OscPacket::Message(message("/VMC/Ext/T", floats(1))),
                    OscPacket::Message(message("/VMC/Ext/Root/Pos", {
                        let mut a = vec![OscType::String("root".into())];
                        a.extend(floats(7));
                        a
                    })),
                ];
                for (_, name) in avatar::VMC_BONES {
                    let mut a = vec![OscType::String(name.into())];
                    a.extend(floats(7));
                    content.push(OscPacket::Message(message("/VMC/Ext/Bone/Pos", a)));
                }
                // Timetag (0, 1): "immediately" (OSC 1.0).
                let bundle = OscBundle { timetag: OscTime { seconds: 0, fractional: 1 }, content };
                (vec![OscPacket::Bundle(bundle)], Vec::new())
            }
            OscProtocol::VrChat => {
                let mut packets = vec![
                    OscPacket::Message(message("/tracking/trackers/head/position", floats(3))),
                    OscPacket::Message(message("/tracking/trackers/head/rotation", floats(3))),
                ];
                let mut joints = Vec::new();
                for (n, part) in options.trackers.iter() {
                    packets.push(OscPacket::Message(message(&format!("/tracking/trackers/{n}/position"), floats(3))));
                    packets.push(OscPacket::Message(message(&format!("/tracking/trackers/{n}/rotation"), floats(3))));
                    joints.push(part.joint());
                }
                (packets, joints)
            }
        };
        let n = packets.len();
        OscEncoder {
            protocol,
            options,
            packets,
            tracker_joints,
            unity: UnityPose::default(),
            buf: Vec::with_capacity(BUF_CAPACITY),
            datagrams: Vec::with_capacity(n),
        }
    }

    pub fn protocol(&self) -> OscProtocol {
        self.protocol
    }

    /// The pose in Unity's frame of the last [`OscEncoder::encode_pose`].
    pub fn unity_pose(&self) -> &UnityPose {
        &self.unity
    }

    /// Encodes one pose (`time_s`: the VMC `/VMC/Ext/T` value); the datagrams are then in
    /// [`OscEncoder::datagrams`].
    pub fn encode_pose(&mut self, pose: &LinkPose, time_s: f32) -> Result<(), AvatarError> {
        self.unity.set_from(pose)?;
        let u = &self.unity;
        match self.protocol {
            OscProtocol::Vmc => {
                if let Some(OscPacket::Bundle(b)) = self.packets.first_mut() {
                    for (i, p) in b.content.iter_mut().enumerate() {
                        let OscPacket::Message(m) = p else { continue };
                        match i {
                            0 => {
                                if let Some(OscType::Int(t)) = m.args.get_mut(3) {
                                    *t = 1;
                                }
                            }
                            1 => set_floats(m, 0, &[time_s]),
                            2 => set_floats(m, 1, &pos_rot(Vec3::new(0.0, self.options.root_height_m, 0.0), Quat::IDENTITY)),
                            _ => {
                                let j = avatar::VMC_BONES.get(i - VMC_FIXED).map_or(0, |b| b.0);
                                set_floats(m, 1, &pos_rot(u.offsets_m[j], u.local[j]));
                            }
                        }
                    }
                }
            }
            OscProtocol::VrChat => {
                for (i, p) in self.packets.iter_mut().enumerate() {
                    let OscPacket::Message(m) = p else { continue };
                    let values = match i {
                        0 => [0.0; 3],
                        1 => [0.0; 3],
                        _ => {
                            let j = self.tracker_joints.get((i - 2) / 2).copied().unwrap_or(0);
                            if i % 2 == 0 {
                                u.joints_m[j].to_array()
                            } else {
                                avatar::unity_euler_deg(u.global[j])
                            }
                        }
                    };
                    set_floats(m, 0, &values);
                }
            }
        }
        self.encode_all();
        Ok(())
    }

    /// Encodes a tracking-status update: VMC `/VMC/Ext/OK` with tracking status 1 or 0
    /// and `/VMC/Ext/T`; VRChat has no such message (no datagram).
    pub fn encode_status(&mut self, tracking: bool, time_s: f32) {
        self.buf.clear();
        self.datagrams.clear();
        if self.protocol != OscProtocol::Vmc {
            return;
        }
        let Some(OscPacket::Bundle(b)) = self.packets.first_mut() else { return };
        if let Some(OscPacket::Message(m)) = b.content.get_mut(0) {
            if let Some(OscType::Int(t)) = m.args.get_mut(3) {
                *t = i32::from(tracking);
            }
        }
        if let Some(OscPacket::Message(m)) = b.content.get_mut(1) {
            set_floats(m, 0, &[time_s]);
        }
        // A bundle of the first two messages only: encode them by hand into the buffer
        // (the bundle header, then each element with its length).
        self.buf.extend_from_slice(b"#bundle\0");
        self.buf.extend_from_slice(&0u32.to_be_bytes());
        self.buf.extend_from_slice(&1u32.to_be_bytes());
        for p in b.content.iter().take(2) {
            let at = self.buf.len();
            self.buf.extend_from_slice(&[0; 4]);
            let n = rosc::encoder::encode_into(p, &mut self.buf).unwrap_or(0);
            if let Some(len) = self.buf.get_mut(at..at + 4) {
                len.copy_from_slice(&(n as u32).to_be_bytes());
            }
        }
        self.datagrams.push((0, self.buf.len()));
    }

    fn encode_all(&mut self) {
        self.buf.clear();
        self.datagrams.clear();
        for p in &self.packets {
            let start = self.buf.len();
            // Encoding into a Vec cannot fail (`Infallible`).
            let n = rosc::encoder::encode_into(p, &mut self.buf).unwrap_or(0);
            self.datagrams.push((start, start + n));
        }
    }

    /// The datagrams of the last encode, in sending order.
    pub fn datagrams(&self) -> impl Iterator<Item = &[u8]> + '_ {
        self.datagrams.iter().filter_map(|&(a, b)| self.buf.get(a..b))
    }
}

/// Counters of an [`OscLink`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OscSendStats {
    pub datagrams_sent: u64,
    pub datagrams_dropped: u64,
}

/// An OSC sender to one avatar app: never blocks, drops what it cannot send.
pub struct OscLink {
    socket: UdpSocket,
    peer: SocketAddr,
    encoder: OscEncoder,
    stats: OscSendStats,
}

/// Resolves `addr` and checks the loopback rule: every address it resolves to must be a
/// loopback address unless `allow_remote`.
pub fn resolve_peer(protocol: OscProtocol, addr: &str, allow_remote: bool) -> Result<SocketAddr, OscOpenError> {
    let p = protocol.name();
    let all: Vec<SocketAddr> = addr
        .to_socket_addrs()
        .map_err(|source| OscOpenError::Resolve { protocol: p, addr: addr.to_owned(), source })?
        .collect();
    let first = *all.first().ok_or_else(|| OscOpenError::NoAddress { protocol: p, addr: addr.to_owned() })?;
    if !allow_remote {
        if let Some(bad) = all.iter().find(|a| !a.ip().is_loopback()) {
            return Err(OscOpenError::NotLoopback { protocol: p, addr: addr.to_owned(), resolved: *bad });
        }
    }
    Ok(first)
}

impl OscLink {
    /// A non-blocking UDP socket connected to `peer` (`host:port`).
    pub fn connect(protocol: OscProtocol, peer: &str, options: OscOptions) -> Result<OscLink, OscOpenError> {
        let p = protocol.name();
        let peer = resolve_peer(protocol, peer, options.allow_remote)?;
        let local: SocketAddr = if peer.is_ipv4() { ([0, 0, 0, 0], 0).into() } else { ([0u16; 8], 0).into() };
        let sock_err = |source| OscOpenError::Socket { protocol: p, peer, source };
        let socket = UdpSocket::bind(local).map_err(sock_err)?;
        socket.connect(peer).map_err(sock_err)?;
        socket.set_nonblocking(true).map_err(sock_err)?;
        Ok(OscLink { socket, peer, encoder: OscEncoder::new(protocol, options), stats: OscSendStats::default() })
    }

    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    pub fn protocol(&self) -> OscProtocol {
        self.encoder.protocol()
    }

    pub fn stats(&self) -> OscSendStats {
        self.stats
    }

    /// Sends one pose; returns the datagrams sent. The first failing datagram's error is
    /// returned after the others were tried.
    pub fn send_pose(&mut self, pose: &LinkPose, time_s: f32) -> Result<usize, OscSendError> {
        self.encoder.encode_pose(pose, time_s)?;
        self.flush_datagrams()
    }

    /// Sends a tracking-status update (VMC only; VRChat: nothing is sent).
    pub fn send_status(&mut self, tracking: bool, time_s: f32) -> Result<usize, OscSendError> {
        self.encoder.encode_status(tracking, time_s);
        self.flush_datagrams()
    }

    fn flush_datagrams(&mut self) -> Result<usize, OscSendError> {
        let (mut sent, mut first_err) = (0usize, None);
        for d in self.encoder.datagrams() {
            match self.socket.send(d) {
                Ok(_) => {
                    sent += 1;
                    self.stats.datagrams_sent += 1;
                }
                Err(e) => {
                    self.stats.datagrams_dropped += 1;
                    if first_err.is_none() {
                        first_err = Some(if e.kind() == io::ErrorKind::WouldBlock {
                            OscSendError::WouldBlock { peer: self.peer }
                        } else {
                            OscSendError::Io { peer: self.peer, source: e }
                        });
                    }
                }
            }
        }
        match first_err {
            Some(e) => Err(e),
            None => Ok(sent),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decoded(enc: &OscEncoder) -> Vec<OscPacket> {
        enc.datagrams()
            .map(|d| {
                let (rest, p) = rosc::decoder::decode_udp(d).expect("valid OSC");
                assert!(rest.is_empty());
                p
            })
            .collect()
    }

    #[test]
    fn vmc_status_is_a_bundle_of_ok_and_time() {
        let mut enc = OscEncoder::new(OscProtocol::Vmc, OscOptions::default());
        for (tracking, flag) in [(false, 0), (true, 1)] {
            enc.encode_status(tracking, 2.5);
            let p = decoded(&enc);
            assert_eq!(p.len(), 1);
            let OscPacket::Bundle(b) = &p[0] else { panic!("a bundle") };
            assert_eq!(b.timetag, OscTime { seconds: 0, fractional: 1 });
            assert_eq!(
                b.content,
                vec![
                    OscPacket::Message(message(
                        "/VMC/Ext/OK",
                        vec![OscType::Int(1), OscType::Int(3), OscType::Int(0), OscType::Int(flag)]
                    )),
                    OscPacket::Message(message("/VMC/Ext/T", vec![OscType::Float(2.5)])),
                ]
            );
        }
        // VRChat has no status message.
        let mut enc = OscEncoder::new(OscProtocol::VrChat, OscOptions::default());
        enc.encode_status(false, 0.0);
        assert_eq!(enc.datagrams().count(), 0);
    }

    #[test]
    fn vrchat_sends_only_the_mapped_trackers() {
        let options = OscOptions { trackers: TrackerMap::parse("left_foot=4,hip=2").unwrap(), ..Default::default() };
        let mut enc = OscEncoder::new(OscProtocol::VrChat, options);
        let pose = LinkPose {
            ts_capture_ns: 0,
            confidence: 1.0,
            joints_in_head_m: core::array::from_fn(|j| [j as f32 * 0.01, -0.5, 0.2]),
            rotations: Some([[0.0, 0.0, 0.0, 1.0]; 24]),
            betas: None,
            root_relative: false,
            in_view_mask: None,
        };
        enc.encode_pose(&pose, 0.0).unwrap();
        let addrs: Vec<String> = decoded(&enc)
            .into_iter()
            .map(|p| match p {
                OscPacket::Message(m) => m.addr,
                OscPacket::Bundle(_) => panic!("no bundles for VRChat"),
            })
            .collect();
        assert_eq!(
            addrs,
            [
                "/tracking/trackers/head/position",
                "/tracking/trackers/head/rotation",
                "/tracking/trackers/2/position",
                "/tracking/trackers/2/rotation",
                "/tracking/trackers/4/position",
                "/tracking/trackers/4/rotation",
            ]
        );
        // Tracker 4 is the left ankle (joint 7), mirrored.
        let OscPacket::Message(m) = &decoded(&enc)[4] else { panic!() };
        assert_eq!(m.args, vec![OscType::Float(-0.07), OscType::Float(-0.5), OscType::Float(0.2)]);
        let mut no_rot = pose;
        no_rot.rotations = None;
        assert!(matches!(enc.encode_pose(&no_rot, 0.0), Err(AvatarError::NoRotations)));
    }

    #[test]
    fn non_loopback_is_refused_unless_allowed() {
        let err = resolve_peer(OscProtocol::Vmc, "192.0.2.10:39539", false).unwrap_err();
        assert!(matches!(err, OscOpenError::NotLoopback { .. }), "{err}");
        assert!(err.to_string().contains("allow_remote_osc"));
        assert!(resolve_peer(OscProtocol::Vmc, "192.0.2.10:39539", true).is_ok());
        assert!(resolve_peer(OscProtocol::VrChat, "127.0.0.1:9000", false).is_ok());
        assert!(resolve_peer(OscProtocol::VrChat, "[::1]:9000", false).is_ok());
        assert!(matches!(
            resolve_peer(OscProtocol::VrChat, "no-port", false),
            Err(OscOpenError::Resolve { .. })
        ));
    }
}
pub use rosc;
