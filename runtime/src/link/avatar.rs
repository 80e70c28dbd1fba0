//! From a link pose to what avatar apps take: Unity's frame, Humanoid bones with local
//! rotations and offsets (VMC), and world-space trackers (VRChat). `no_std`, no allocation.
//!
//! Contract (`docs/interop.md` has the why and the pictures in words):
//! - Input: a [`crate::link::LinkPose`] with rotations: joints in the head frame (the mount's
//!   fixed frame: x to the wearer's left, y up, z forward, right-handed, metres),
//!   rotation 0 the body's orientation in the head frame, rotations 1..23 relative to the
//!   SMPL parent.
//! - Unity's frame is left-handed, x right, y up, z forward. The change is the mirror
//!   `x -> -x`: points `(x, y, z) -> (-x, y, z)`, quaternions
//!   `(x, y, z, w) -> (x, -y, -z, w)` (the same rotation seen in the mirror), so a body
//!   rebuilt in Unity from mirrored local rotations and mirrored offsets is the mirror of
//!   the SMPL body: the wearer's left stays the avatar's left.
//! - Local offsets: bone `j`'s offset from its parent `p` in the parent's frame,
//!   `R_p^-1 (J_j - J_p)` with `R_p` the parent's global rotation; for SMPL these are the
//!   shaped rest-pose offsets, so forward kinematics from them and the local rotations
//!   gives back the joints exactly (to float rounding).

use glam::{EulerRot, Quat, Vec3};

use super::wire::{LinkPose, NUM_JOINTS};

/// SMPL's kinematic tree and joint names (the `smpl` module's, here for the bone code).
pub use crate::smpl::{SMPL_JOINT_NAMES, SMPL_PARENTS};

/// The SMPL joints that have a Unity `HumanBodyBones` bone, with its name. SMPL 22 and
/// 23 (the hand ends, past the wrists) have none: VMC's finger bones start at the
/// knuckles, which SMPL does not model. Every parent of a mapped joint is mapped, so the
/// local transforms chain to the Hips without a gap.
pub const VMC_BONES: [(usize, &str); 22] = [
    (0, "Hips"),
    (1, "LeftUpperLeg"),
    (2, "RightUpperLeg"),
    (3, "Spine"),
    (4, "LeftLowerLeg"),
    (5, "RightLowerLeg"),
    (6, "Chest"),
    (7, "LeftFoot"),
    (8, "RightFoot"),
    (9, "UpperChest"),
    (10, "LeftToes"),
    (11, "RightToes"),
    (12, "Neck"),
    (13, "LeftShoulder"),
    (14, "RightShoulder"),
    (15, "Head"),
    (16, "LeftUpperArm"),
    (17, "RightUpperArm"),
    (18, "LeftLowerArm"),
    (19, "RightLowerArm"),
    (20, "LeftHand"),
    (21, "RightHand"),
];

/// Body parts a VRChat tracker can be put on, with the SMPL joint it follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackerPart {
    Hip,
    Chest,
    LeftFoot,
    RightFoot,
    LeftKnee,
    RightKnee,
    LeftElbow,
    RightElbow,
}

impl TrackerPart {
    pub const ALL: [TrackerPart; 8] = [
        TrackerPart::Hip,
        TrackerPart::Chest,
        TrackerPart::LeftFoot,
        TrackerPart::RightFoot,
        TrackerPart::LeftKnee,
        TrackerPart::RightKnee,
        TrackerPart::LeftElbow,
        TrackerPart::RightElbow,
    ];

    /// The SMPL joint the tracker sits on.
    pub const fn joint(self) -> usize {
        match self {
            TrackerPart::Hip => 0,
            TrackerPart::Chest => 9,
            TrackerPart::LeftFoot => 7,
            TrackerPart::RightFoot => 8,
            TrackerPart::LeftKnee => 4,
            TrackerPart::RightKnee => 5,
            TrackerPart::LeftElbow => 18,
            TrackerPart::RightElbow => 19,
        }
    }

    pub const fn name(self) -> &'static str {
        match self {
            TrackerPart::Hip => "hip",
            TrackerPart::Chest => "chest",
            TrackerPart::LeftFoot => "left_foot",
            TrackerPart::RightFoot => "right_foot",
            TrackerPart::LeftKnee => "left_knee",
            TrackerPart::RightKnee => "right_knee",
            TrackerPart::LeftElbow => "left_elbow",
            TrackerPart::RightElbow => "right_elbow",
        }
    }

    pub fn from_name(name: &str) -> Option<TrackerPart> {
        TrackerPart::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// Which VRChat tracker number (1..=8) each body part is sent as; `None`: not sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackerMap {
    /// Indexed like [`TrackerPart::ALL`].
    pub numbers: [Option<u8>; 8],
}

impl TrackerMap {
    /// hip 1, chest 2, left foot 3, right foot 4, left knee 5, right knee 6, left elbow
    /// 7, right elbow 8.
    pub const DEFAULT: TrackerMap = TrackerMap {
        numbers: [Some(1), Some(2), Some(3), Some(4), Some(5), Some(6), Some(7), Some(8)],
    };

    /// `hip=1,chest=2,left_foot=3,...`: the parts named get those numbers, the others are
    /// not sent. Numbers are 1..=8 and used once.
    pub fn parse(spec: &str) -> Result<TrackerMap, TrackerMapError> {
        let mut map = TrackerMap { numbers: [None; 8] };
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (name, n) = item.split_once('=').ok_or(TrackerMapError::Syntax)?;
            let part = TrackerPart::from_name(name.trim()).ok_or(TrackerMapError::Syntax)?;
            let n: u8 = n.trim().parse().map_err(|_| TrackerMapError::Number)?;
            if !(1..=8).contains(&n) {
                return Err(TrackerMapError::Number);
            }
            if map.numbers.contains(&Some(n)) {
                return Err(TrackerMapError::Duplicate { number: n });
            }
            let slot = TrackerPart::ALL.iter().position(|p| *p == part).unwrap_or(0);
            map.numbers[slot] = Some(n);
        }
        Ok(map)
    }

    /// `(number, part)` of each tracker that is sent, by part.
    pub fn iter(&self) -> impl Iterator<Item = (u8, TrackerPart)> + '_ {
        TrackerPart::ALL
            .iter()
            .zip(self.numbers.iter())
            .filter_map(|(p, n)| n.map(|n| (n, *p)))
    }
}

impl Default for TrackerMap {
    fn default() -> Self {
        TrackerMap::DEFAULT
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TrackerMapError {
    #[error("vrchat trackers: expected `part=N,...` with parts hip, chest, left_foot, right_foot, left_knee, right_knee, left_elbow, right_elbow")]
    Syntax,
    #[error("vrchat trackers: expected tracker numbers 1..=8")]
    Number,
    #[error("vrchat trackers: number {number} is given to two parts, expected each at most once")]
    Duplicate { number: u8 },
}

/// Head frame -> Unity: a point.
pub fn unity_from_head_point(p: [f32; 3]) -> Vec3 {
    Vec3::new(-p[0], p[1], p[2])
}

/// Head frame -> Unity: a rotation (the mirror `x -> -x` conjugating it).
pub fn unity_from_head_rotation(q: Quat) -> Quat {
    Quat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

/// Unity `Transform.eulerAngles` of a rotation, degrees `(x, y, z)`: Unity applies z,
/// then x, then y (`Quaternion.Euler(x, y, z) = Ry * Rx * Rz`).
pub fn unity_euler_deg(q: Quat) -> [f32; 3] {
    let (y, x, z) = q.to_euler(EulerRot::YXZ);
    [x.to_degrees(), y.to_degrees(), z.to_degrees()]
}

/// A pose in Unity's frame with what VMC and VRChat need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnityPose {
    /// Joints, Unity frame (mirrored head frame), metres.
    pub joints_m: [Vec3; NUM_JOINTS],
    /// Global rotation of each joint's frame, Unity frame.
    pub global: [Quat; NUM_JOINTS],
    /// Rotation relative to the parent (joint 0: the global one), Unity frame.
    pub local: [Quat; NUM_JOINTS],
    /// Offset from the parent in the parent's frame (joint 0: its position), metres.
    pub offsets_m: [Vec3; NUM_JOINTS],
}

impl Default for UnityPose {
    fn default() -> Self {
        UnityPose {
            joints_m: [Vec3::ZERO; NUM_JOINTS],
            global: [Quat::IDENTITY; NUM_JOINTS],
            local: [Quat::IDENTITY; NUM_JOINTS],
            offsets_m: [Vec3::ZERO; NUM_JOINTS],
        }
    }
}

/// Why a pose cannot be turned into a [`UnityPose`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum AvatarError {
    #[error("avatar link: the pose has no rotations (flag `rotations`), expected them for local bone rotations")]
    NoRotations,
}

impl UnityPose {
    /// Fills `self` from `pose` (which must carry rotations).
    pub fn set_from(&mut self, pose: &LinkPose) -> Result<(), AvatarError> {
        let rotations = pose.rotations.as_ref().ok_or(AvatarError::NoRotations)?;
        let mut global_head = [Quat::IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let local = Quat::from_array(rotations[j]).normalize();
            let parent = SMPL_PARENTS[j] as usize;
            let joint = Vec3::from_array(pose.joints_in_head_m[j]);
            let (global, offset) = match global_head.get(parent) {
                Some(pg) => {
                    let pj = Vec3::from_array(pose.joints_in_head_m[parent]);
                    ((*pg * local).normalize(), pg.inverse() * (joint - pj))
                }
                None => (local, joint),
            };
            global_head[j] = global;
            self.joints_m[j] = unity_from_head_point(joint.to_array());
            self.global[j] = unity_from_head_rotation(global);
            self.local[j] = unity_from_head_rotation(local);
            self.offsets_m[j] = unity_from_head_point(offset.to_array());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_pose() -> LinkPose {
        // Forward kinematics in the head frame from made-up offsets and rotations.
        let mut rotations = [[0.0f32; 4]; NUM_JOINTS];
        let mut joints = [[0.0f32; 3]; NUM_JOINTS];
        let mut global = [Quat::IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let t = j as f32;
            let local = Quat::from_euler(EulerRot::XYZ, 0.1 * t.sin(), 0.3 * t.cos(), 0.05 * t);
            rotations[j] = local.to_array();
            let offset = Vec3::new(0.02 * t.cos(), -0.1, 0.01 * t);
            match SMPL_PARENTS.get(j).map(|&p| p as usize).filter(|&p| p < NUM_JOINTS) {
                Some(p) => {
                    global[j] = global[p] * local;
                    joints[j] = (Vec3::from_array(joints[p]) + global[p] * offset).to_array();
                }
                None => {
                    global[j] = local;
                    joints[j] = [0.05, -0.6, 0.2];
                }
            }
        }
        LinkPose {
            ts_capture_ns: 0,
            confidence: 1.0,
            joints_in_head_m: joints,
            rotations: Some(rotations),
            betas: None,
            root_relative: false,
            in_view_mask: None,
        }
    }

    #[test]
    fn local_transforms_rebuild_the_mirrored_joints() {
        let pose = test_pose();
        let mut u = UnityPose::default();
        u.set_from(&pose).unwrap();
        let mut g = [Quat::IDENTITY; NUM_JOINTS];
        let mut p = [Vec3::ZERO; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            match SMPL_PARENTS.get(j).map(|&x| x as usize).filter(|&x| x < NUM_JOINTS) {
                Some(par) => {
                    g[j] = g[par] * u.local[j];
                    p[j] = p[par] + g[par] * u.offsets_m[j];
                }
                None => {
                    g[j] = u.local[j];
                    p[j] = u.offsets_m[j];
                }
            }
            let want = Vec3::new(-pose.joints_in_head_m[j][0], pose.joints_in_head_m[j][1], pose.joints_in_head_m[j][2]);
            assert!((p[j] - want).length() < 1e-5, "joint {j}: {:?} vs {want:?}", p[j]);
            assert!(g[j].angle_between(u.global[j]) < 1e-3);
        }
    }

    #[test]
    fn mirror_of_a_rotation_is_the_rotation_seen_in_the_mirror() {
        let q = Quat::from_euler(EulerRot::XYZ, 0.4, -0.7, 1.1);
        let v = Vec3::new(0.3, -0.2, 0.9);
        let m = |v: Vec3| Vec3::new(-v.x, v.y, v.z);
        let lhs = unity_from_head_rotation(q) * m(v);
        assert!((lhs - m(q * v)).length() < 1e-6);
    }

    #[test]
    fn euler_is_unitys_order() {
        let q = Quat::from_rotation_y(0.5) * Quat::from_rotation_x(-0.3) * Quat::from_rotation_z(0.2);
        let e = unity_euler_deg(q);
        assert!((e[0] + 0.3f32.to_degrees()).abs() < 1e-3);
        assert!((e[1] - 0.5f32.to_degrees()).abs() < 1e-3);
        assert!((e[2] - 0.2f32.to_degrees()).abs() < 1e-3);
    }

    #[test]
    fn tracker_map_parses_and_refuses() {
        let m = TrackerMap::parse("hip=3, left_foot=1").unwrap();
        let v: heapless::Vec<(u8, TrackerPart), 8> = m.iter().collect();
        assert_eq!(v.as_slice(), &[(3, TrackerPart::Hip), (1, TrackerPart::LeftFoot)]);
        assert_eq!(TrackerMap::parse("hip=9"), Err(TrackerMapError::Number));
        assert_eq!(TrackerMap::parse("hip=1,chest=1"), Err(TrackerMapError::Duplicate { number: 1 }));
        assert_eq!(TrackerMap::parse("tail=1"), Err(TrackerMapError::Syntax));
        assert_eq!(TrackerMap::parse("").unwrap().iter().count(), 0);
    }

    #[test]
    fn no_rotations_is_an_error() {
        let mut pose = test_pose();
        pose.rotations = None;
        assert_eq!(UnityPose::default().set_from(&pose), Err(AvatarError::NoRotations));
    }
}
