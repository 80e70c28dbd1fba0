//! The compact joint decoder: SMPL's joint forward pass without the mesh.
//!
//! SMPL's joints are `J_regressor @ (v_template + shapedirs . betas)`, which is linear
//! in the betas, so the decoder keeps only `J_regressor @ v_template` (24 x 3 rest
//! joints) and `J_regressor @ shapedirs` (24 x 3 x 10 joint shape directions), plus the
//! parents: 3.2 KB instead of the mesh. Posing is smplx's `batch_rigid_transform`:
//! `G_0 = [R_0 | J_0]`, `G_i = G_parent(i) [R_i | J_i - J_parent(i)]`, and the posed
//! joint `i` is `G_i`'s translation. Everything runs in f32 on fixed arrays, with no
//! allocation; `no_std`.

use glam::{Affine3A, Mat3, Vec3};

use super::{NUM_BETAS, NUM_JOINTS, ROOT_PARENT};

/// Why [`JointDecoder::decode_joints`] rejected its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A shape parameter is NaN or infinite.
    #[error("betas[{index}] is NaN or infinite (expected a finite shape parameter)")]
    NonFiniteBeta {
        /// Index into `betas`.
        index: usize,
    },
    /// A rotation matrix has a NaN or infinite entry.
    #[error("rotations[{joint}] has a NaN or infinite entry (expected a finite rotation matrix)")]
    NonFiniteRotation {
        /// Joint index (0 = global orientation).
        joint: usize,
    },
}

/// Why a [`JointDecoder`] could not be built from its parts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BuildError {
    /// A template joint or a joint shape direction is NaN or infinite.
    #[error("joint decoder field `{field}` of joint {joint} is NaN or infinite (expected finite metres)")]
    NonFinite {
        /// `rest_joints_m` or `joint_shape_dirs_m`.
        field: &'static str,
        /// Joint index.
        joint: usize,
    },
    /// The kinematic tree is not SMPL-ordered.
    #[error("joint {joint} has parent {parent} (expected {ROOT_PARENT} for joint 0 and a parent below the joint's own index otherwise)")]
    BadParent {
        /// Joint index.
        joint: usize,
        /// The parent found.
        parent: u8,
    },
}

/// SMPL joints from betas and rotations, without the mesh. See the module docs.
///
/// Invariants (checked by every constructor): all values finite, `parents[0] ==`
/// [`ROOT_PARENT`], `parents[i] < i` for `i > 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct JointDecoder {
    pub(super) rest_joints_m: [Vec3; NUM_JOINTS],
    pub(super) joint_shape_dirs_m: [[Vec3; NUM_BETAS]; NUM_JOINTS],
    pub(super) parents: [u8; NUM_JOINTS],
}

const _: () = assert!(core::mem::size_of::<JointDecoder>() == 4 * 3 * NUM_JOINTS * (NUM_BETAS + 1) + NUM_JOINTS);

impl JointDecoder {
    /// Builds a decoder from the template joints (`J_regressor @ v_template`, metres), the
    /// joint shape directions (`[joint][beta]`, `J_regressor @ shapedirs`, metres per unit
    /// beta) and the parents (root: [`ROOT_PARENT`]).
    pub fn new(
        rest_joints_m: [Vec3; NUM_JOINTS],
        joint_shape_dirs_m: [[Vec3; NUM_BETAS]; NUM_JOINTS],
        parents: [u8; NUM_JOINTS],
    ) -> Result<Self, BuildError> {
        for (joint, (rest, dirs)) in rest_joints_m.iter().zip(joint_shape_dirs_m.iter()).enumerate() {
            if !rest.is_finite() {
                return Err(BuildError::NonFinite { field: "rest_joints_m", joint });
            }
            if !dirs.iter().all(|d| d.is_finite()) {
                return Err(BuildError::NonFinite { field: "joint_shape_dirs_m", joint });
            }
        }
        for (joint, &parent) in parents.iter().enumerate() {
            let ok = if joint == 0 { parent == ROOT_PARENT } else { (parent as usize) < joint };
            if !ok {
                return Err(BuildError::BadParent { joint, parent });
            }
        }
        Ok(Self { rest_joints_m, joint_shape_dirs_m, parents })
    }

    /// The template joints (betas = 0, rest pose), body frame, metres.
    pub fn rest_joints_m(&self) -> &[Vec3; NUM_JOINTS] {
        &self.rest_joints_m
    }

    /// The joint shape directions, `[joint][beta]`, metres per unit beta.
    pub fn joint_shape_dirs_m(&self) -> &[[Vec3; NUM_BETAS]; NUM_JOINTS] {
        &self.joint_shape_dirs_m
    }

    /// The parents, root first ([`ROOT_PARENT`]).
    pub fn parents(&self) -> &[u8; NUM_JOINTS] {
        &self.parents
    }

    /// The shaped rest-pose joints for `betas`: `J_template + J_shapedirs . betas`.
    pub fn shaped_rest_joints(
        &self,
        betas: &[f32; NUM_BETAS],
        out: &mut [Vec3; NUM_JOINTS],
    ) -> Result<(), DecodeError> {
        check_betas(betas)?;
        self.shape(betas, out);
        Ok(())
    }

    fn shape(&self, betas: &[f32; NUM_BETAS], out: &mut [Vec3; NUM_JOINTS]) {
        for ((o, rest), dirs) in out.iter_mut().zip(self.rest_joints_m.iter()).zip(self.joint_shape_dirs_m.iter()) {
            let mut j = *rest;
            for (d, &b) in dirs.iter().zip(betas.iter()) {
                j += *d * b;
            }
            *o = j;
        }
    }

    /// Posed joints in the body frame, metres (smplx's `J_transformed`; no translation).
    ///
    /// `rotations` are used as given (they should be rotations: decode 6D with
    /// [`super::rotation::rot6d_to_mat3`]). Errors name the first non-finite parameter;
    /// `out` is unspecified after an error.
    pub fn decode_joints(
        &self,
        betas: &[f32; NUM_BETAS],
        rotations: &[Mat3; NUM_JOINTS],
        out: &mut [Vec3; NUM_JOINTS],
    ) -> Result<(), DecodeError> {
        let mut frames = [Affine3A::IDENTITY; NUM_JOINTS];
        self.decode_joints_and_frames(betas, rotations, out, &mut frames)
    }

    /// [`Self::decode_joints`], also writing each joint's global frame `body_from_joint`:
    /// the rigid transform taking joint `i`'s local frame (origin at the joint, axes the
    /// rest-pose body axes rotated by the chain `R_0 ... R_i`) to the body frame. Its
    /// translation is the posed joint; `frames[HEAD_JOINT]` is the head frame.
    pub fn decode_joints_and_frames(
        &self,
        betas: &[f32; NUM_BETAS],
        rotations: &[Mat3; NUM_JOINTS],
        joints_out: &mut [Vec3; NUM_JOINTS],
        frames_out: &mut [Affine3A; NUM_JOINTS],
    ) -> Result<(), DecodeError> {
        check_betas(betas)?;
        if let Some(joint) = rotations.iter().position(|r| !r.is_finite()) {
            return Err(DecodeError::NonFiniteRotation { joint });
        }
        let mut rest = [Vec3::ZERO; NUM_JOINTS];
        self.shape(betas, &mut rest);
        self.pose(&rest, rotations, frames_out);
        for (j, f) in joints_out.iter_mut().zip(frames_out.iter()) {
            *j = Vec3::from(f.translation);
        }
        Ok(())
    }

    /// The kinematic chain over already-shaped rest joints (inputs checked).
    pub(super) fn pose(
        &self,
        rest_m: &[Vec3; NUM_JOINTS],
        rotations: &[Mat3; NUM_JOINTS],
        frames_out: &mut [Affine3A; NUM_JOINTS],
    ) {
        for i in 0..NUM_JOINTS {
            let (done, todo) = frames_out.split_at_mut(i);
            let (Some(frame), Some(&rot), Some(&joint)) = (todo.first_mut(), rotations.get(i), rest_m.get(i)) else {
                return;
            };
            let parent = self.parents.get(i).map_or(ROOT_PARENT, |&p| p) as usize;
            // The constructors guarantee parent < i for i > 0, so `done` holds it.
            *frame = match (done.get(parent), rest_m.get(parent)) {
                (Some(parent_frame), Some(&parent_joint)) => {
                    *parent_frame * Affine3A::from_mat3_translation(rot, joint - parent_joint)
                }
                _ => Affine3A::from_mat3_translation(rot, joint),
            };
        }
    }
}

fn check_betas(betas: &[f32; NUM_BETAS]) -> Result<(), DecodeError> {
    match betas.iter().position(|b| !b.is_finite()) {
        Some(index) => Err(DecodeError::NonFiniteBeta { index }),
        None => Ok(()),
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::smpl::rotation::axis_angle_to_mat3;

    pub use crate::smpl::SMPL_PARENTS;

    /// A decoder with deterministic, non-trivial values.
    pub fn test_decoder() -> JointDecoder {
        let rest = core::array::from_fn(|j| {
            let t = j as f32;
            Vec3::new(0.1 * (t * 0.7).sin(), 0.05 * t - 0.4, 0.02 * (t * 1.3).cos())
        });
        let dirs = core::array::from_fn(|j| {
            core::array::from_fn(|k| {
                let t = (j * NUM_BETAS + k) as f32;
                Vec3::new((t * 0.37).sin(), (t * 0.11).cos(), (t * 0.73).sin()) * 0.01
            })
        });
        JointDecoder::new(rest, dirs, SMPL_PARENTS).unwrap()
    }

    #[test]
    fn rest_pose_gives_shaped_rest_joints() {
        let dec = test_decoder();
        let betas = [0.5, -1.0, 2.0, 0.0, 0.1, -0.3, 1.5, 0.2, -2.0, 0.7];
        let mut shaped = [Vec3::ZERO; NUM_JOINTS];
        dec.shaped_rest_joints(&betas, &mut shaped).unwrap();
        let mut posed = [Vec3::ZERO; NUM_JOINTS];
        dec.decode_joints(&betas, &[Mat3::IDENTITY; NUM_JOINTS], &mut posed).unwrap();
        for j in 0..NUM_JOINTS {
            assert!((posed[j] - shaped[j]).length() < 1e-6);
            let mut expect = dec.rest_joints_m[j];
            for (d, b) in dec.joint_shape_dirs_m[j].iter().zip(betas) {
                expect += *d * b;
            }
            assert!((shaped[j] - expect).length() < 1e-6);
        }
        dec.decode_joints(&[0.0; NUM_BETAS], &[Mat3::IDENTITY; NUM_JOINTS], &mut posed).unwrap();
        for (p, r) in posed.iter().zip(dec.rest_joints_m.iter()) {
            assert!((*p - *r).length() < 1e-6, "{p} vs {r}");
        }
    }

    #[test]
    fn global_orientation_rotates_about_the_root_and_preserves_bone_lengths() {
        let dec = test_decoder();
        let betas = [0.3; NUM_BETAS];
        let mut rest = [Vec3::ZERO; NUM_JOINTS];
        dec.shaped_rest_joints(&betas, &mut rest).unwrap();
        let mut rots = [Mat3::IDENTITY; NUM_JOINTS];
        rots[0] = axis_angle_to_mat3(Vec3::new(0.2, 1.0, -0.4)).unwrap();
        let mut posed = [Vec3::ZERO; NUM_JOINTS];
        dec.decode_joints(&betas, &rots, &mut posed).unwrap();
        assert!((posed[0] - rest[0]).length() < 1e-7, "root moved");
        for j in 1..NUM_JOINTS {
            let expect = rest[0] + rots[0] * (rest[j] - rest[0]);
            assert!((posed[j] - expect).length() < 1e-6);
        }
        // An arbitrary pose keeps every bone's length.
        for (j, r) in rots.iter_mut().enumerate() {
            *r = axis_angle_to_mat3(Vec3::new(0.3, -0.2 * j as f32, 0.1)).unwrap();
        }
        let mut frames = [Affine3A::IDENTITY; NUM_JOINTS];
        dec.decode_joints_and_frames(&betas, &rots, &mut posed, &mut frames).unwrap();
        for j in 1..NUM_JOINTS {
            let p = SMPL_PARENTS[j] as usize;
            let l0 = (rest[j] - rest[p]).length();
            assert!(((posed[j] - posed[p]).length() - l0).abs() < 1e-6);
            assert_eq!(Vec3::from(frames[j].translation), posed[j]);
            // The child sits at its rest offset in the parent's frame.
            let local = frames[p].inverse().transform_point3(posed[j]);
            assert!((local - (rest[j] - rest[p])).length() < 1e-5);
        }
    }

    #[test]
    fn rejects_non_finite_parameters_by_name() {
        let dec = test_decoder();
        let mut out = [Vec3::ZERO; NUM_JOINTS];
        let mut betas = [0.0; NUM_BETAS];
        betas[7] = f32::NAN;
        let rots = [Mat3::IDENTITY; NUM_JOINTS];
        assert_eq!(dec.decode_joints(&betas, &rots, &mut out), Err(DecodeError::NonFiniteBeta { index: 7 }));
        let mut rots = rots;
        rots[12].y_axis.z = f32::NEG_INFINITY;
        assert_eq!(
            dec.decode_joints(&[0.0; NUM_BETAS], &rots, &mut out),
            Err(DecodeError::NonFiniteRotation { joint: 12 })
        );
        let msg = DecodeError::NonFiniteRotation { joint: 12 }.to_string();
        assert!(msg.contains("rotations[12]"), "{msg}");
    }

    #[test]
    fn constructor_rejects_bad_trees_and_values() {
        let dec = test_decoder();
        let mut parents = SMPL_PARENTS;
        parents[5] = 5;
        assert_eq!(
            JointDecoder::new(dec.rest_joints_m, dec.joint_shape_dirs_m, parents),
            Err(BuildError::BadParent { joint: 5, parent: 5 })
        );
        let mut parents = SMPL_PARENTS;
        parents[0] = 0;
        assert!(JointDecoder::new(dec.rest_joints_m, dec.joint_shape_dirs_m, parents).is_err());
        let mut rest = dec.rest_joints_m;
        rest[3].x = f32::NAN;
        assert_eq!(
            JointDecoder::new(rest, dec.joint_shape_dirs_m, SMPL_PARENTS),
            Err(BuildError::NonFinite { field: "rest_joints_m", joint: 3 })
        );
    }
}
