//! SMPL: rotation helpers, the compact joint decoder and full-mesh skinning.
//!
//! Contract of the layer (see `ARCHITECTURE.md`, "Frames and units" and "Model graph"):
//!
//! - Body model frame: SMPL's, Y up, metres, rest T-pose. Joint 0 (the pelvis) is the
//!   root; joint `i > 0` has parent `parents[i] < i`.
//! - Pose: [`NUM_JOINTS`] rotation matrices, entry 0 the global orientation, each one
//!   rotating joint `i`'s local frame relative to its parent, as in `smplx.lbs`. The model
//!   graph emits them in 6D ([`rotation::rot6d_to_mat3`]).
//! - Shape: [`NUM_BETAS`] betas (models with more shape components keep the first ten).
//! - Posed joints are smplx's `J_transformed`: joint 0 stays at its shaped rest position
//!   and the global orientation rotates the body about it. [`JointDecoder`] adds no
//!   translation; [`BodyModel::skin`] adds `transl` to joints and vertices, as smplx's
//!   `SMPL.forward` does.
//!
//! What runs where:
//!
//! - [`rotation`] and [`JointDecoder`] are `no_std` and never allocate; the decoder is
//!   derived once from a body model (24 template joints, 24 x 3 x 10 joint shape
//!   directions and the parents) and travels to the device as a [`JointDecoderBlob`]
//!   (versioned, CRC-32 checked, little-endian), read in place from flash.
//! - [`BodyModel`] (`std`) loads any SMPL-layout `.npz` and skins the full mesh into
//!   caller buffers with no per-call allocation.

pub mod rotation;

mod blob;
mod decoder;

#[cfg(feature = "std")]
mod body;
#[cfg(feature = "std")]
pub mod npz;

/// The glam types of this API, re-exported so callers need not match glam's version.
pub use glam::{Affine3A, Mat3, Vec3};

pub use blob::{BlobError, EncodeBlobError, JointDecoderBlob, BLOB_MAGIC, BLOB_VERSION};
pub use decoder::{BuildError, DecodeError, JointDecoder};

#[cfg(feature = "std")]
pub use body::{write_obj, BodyModel, LoadError, ObjError, SkinError};

/// Number of SMPL body joints (the root included).
pub const NUM_JOINTS: usize = 24;
/// Number of shape parameters the runtime uses.
pub const NUM_BETAS: usize = 10;
/// Number of pose blend-shape features: 9 entries of `R - I` for each non-root joint.
pub const NUM_POSE_FEATURES: usize = 9 * (NUM_JOINTS - 1);
/// The parent index stored for the root joint.
pub const ROOT_PARENT: u8 = u8::MAX;

/// The SMPL head joint, whose frame the pipeline uses for the mount extrinsics.
pub const HEAD_JOINT: usize = 15;

/// SMPL's kinematic tree: the parent of each joint ([`ROOT_PARENT`] for the pelvis). A
/// body model file carries its own (`kintree_table`); this is SMPL's, for the tools
/// (skeleton drawings, BVH, avatar bones) and tests.
pub const SMPL_PARENTS: [u8; NUM_JOINTS] =
    [ROOT_PARENT, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21];

/// SMPL's joint names, in joint order.
pub const SMPL_JOINT_NAMES: [&str; NUM_JOINTS] = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
];

const _: () = assert!(NUM_JOINTS <= ROOT_PARENT as usize);
const _: () = assert!(NUM_POSE_FEATURES == 207);
