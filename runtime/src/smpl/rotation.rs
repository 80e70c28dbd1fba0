//! Rotation representations: axis-angle, 3x3 matrices and the model graph's 6D form.
//!
//! Contract (`ARCHITECTURE.md`, "Model graph"): a 6D rotation is the first two columns
//! `a1, a2` of the matrix; decoding orthonormalises them by Gram-Schmidt,
//! `b1 = a1/|a1|`, `b2 = normalise(a2 - (b1.a2) b1)`, `b3 = b1 x b2`, `R = [b1 b2 b3]`
//! (columns). Axis-angle vectors are `angle * unit_axis` (radians), as in SMPL's pose
//! parameters. Matrices act on column vectors (`v_rotated = R v`).
//!
//! Every function rejects non-finite input with [`RotationError::NonFinite`]. The
//! conversions that need precision near an edge case (Rodrigues near 0, matrix to
//! axis-angle near pi, nearest rotation) work in f64 internally and round once.
//! `no_std`: float math goes through `libm` / glam's libm backend.

use glam::{DMat3, DQuat, DVec3, Mat3, Vec3};

use super::NUM_JOINTS;

/// Why a rotation conversion failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RotationError {
    /// An input component is NaN or infinite.
    #[error("rotation input `{input}` has a NaN or infinite component (expected finite values)")]
    NonFinite {
        /// Which input: `axis_angle`, `matrix`, `rot6d`.
        input: &'static str,
    },
    /// The input does not determine a rotation.
    #[error("rotation input `{input}` is degenerate: {reason}")]
    Degenerate {
        /// Which input.
        input: &'static str,
        /// What is wrong and what was expected.
        reason: &'static str,
    },
}

/// A rotation conversion failed for one joint of a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the rotation of pose joint {joint} is invalid")]
pub struct JointRotationError {
    /// The joint index (0 = global orientation).
    pub joint: usize,
    /// What went wrong.
    #[source]
    pub source: RotationError,
}

/// Below this angle (rad) Rodrigues uses its Taylor series (f64: the series' next term
/// is below 1e-17 there).
const SMALL_ANGLE_RAD: f64 = 1e-4;

/// Axis-angle (radians, `angle * axis`) to a rotation matrix, Rodrigues' formula.
///
/// Exact at 0 (identity) and smooth through it: below 1e-4 rad the coefficients
/// `sin t / t` and `(1 - cos t) / t^2` come from their Taylor series.
pub fn axis_angle_to_mat3(axis_angle: Vec3) -> Result<Mat3, RotationError> {
    if !axis_angle.is_finite() {
        return Err(RotationError::NonFinite { input: "axis_angle" });
    }
    Ok(axis_angle_to_dmat3(axis_angle.as_dvec3()).as_mat3())
}

/// [`axis_angle_to_mat3`] in f64, for callers that accumulate in f64. Expects finite input.
pub fn axis_angle_to_dmat3(r: DVec3) -> DMat3 {
    let theta2 = r.length_squared();
    let (s, c) = if theta2 < SMALL_ANGLE_RAD * SMALL_ANGLE_RAD {
        // sin t / t = 1 - t^2/6 + ..., (1 - cos t) / t^2 = 1/2 - t^2/24 + ...
        (1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
    } else {
        let theta = libm::sqrt(theta2);
        let half_sin = libm::sin(0.5 * theta);
        // 1 - cos t = 2 sin^2(t/2): no cancellation for small t.
        (libm::sin(theta) / theta, 2.0 * half_sin * half_sin / theta2)
    };
    let k = skew(r);
    DMat3::IDENTITY + k * s + (k * k) * c
}

fn skew(r: DVec3) -> DMat3 {
    // Columns of [r]x, so that skew(r) * v = r x v.
    DMat3::from_cols(
        DVec3::new(0.0, r.z, -r.y),
        DVec3::new(-r.z, 0.0, r.x),
        DVec3::new(r.y, -r.x, 0.0),
    )
}

/// A rotation matrix to axis-angle (radians, angle in `[0, pi]`).
///
/// Goes through a unit quaternion (Shepperd's branch on the largest diagonal term), so it
/// stays accurate near 0 and near pi, where the trace formula loses the axis. Expects a
/// rotation: orthonormalise raw matrices first with [`nearest_rotation`].
pub fn mat3_to_axis_angle(rot: Mat3) -> Result<Vec3, RotationError> {
    if !rot.is_finite() {
        return Err(RotationError::NonFinite { input: "matrix" });
    }
    let mut q = DQuat::from_mat3(&rot.as_dmat3());
    if q.w < 0.0 {
        q = -q;
    }
    let xyz = DVec3::new(q.x, q.y, q.z);
    let n = xyz.length();
    if !(n > 0.0 || q.w > 0.0) {
        return Err(RotationError::Degenerate { input: "matrix", reason: "not a rotation (zero quaternion)" });
    }
    let theta = 2.0 * libm::atan2(n, q.w);
    // theta / n -> 2 / w as n -> 0 (error O(n^2), below f64 epsilon for n < 1e-8).
    let scale = if n < 1e-8 { 2.0 / q.w } else { theta / n };
    Ok((xyz * scale).as_vec3())
}

/// The model graph's 6D form `[a1, a2]` (first two columns) to a rotation matrix, by the
/// contract's Gram-Schmidt. f32, the same arithmetic as the PyTorch side.
///
/// Errors when `|a1|` is zero or `a2` is parallel to `a1` (within about 1e-6 rad).
pub fn rot6d_to_mat3(rot6d: &[f32; 6]) -> Result<Mat3, RotationError> {
    let [a1x, a1y, a1z, a2x, a2y, a2z] = *rot6d;
    let a1 = Vec3::new(a1x, a1y, a1z);
    let a2 = Vec3::new(a2x, a2y, a2z);
    if !(a1.is_finite() && a2.is_finite()) {
        return Err(RotationError::NonFinite { input: "rot6d" });
    }
    let n1 = a1.length();
    if n1 <= 1e-12 {
        return Err(RotationError::Degenerate { input: "rot6d", reason: "first column a1 has zero length (expected |a1| > 1e-12)" });
    }
    let b1 = a1 / n1;
    let u2 = a2 - b1 * b1.dot(a2);
    let n2 = u2.length();
    if n2 <= 1e-6 * a2.length() || n2 <= 1e-12 {
        return Err(RotationError::Degenerate {
            input: "rot6d",
            reason: "second column a2 is zero or parallel to a1 (expected a component orthogonal to a1)",
        });
    }
    let b2 = u2 / n2;
    Ok(Mat3::from_cols(b1, b2, b1.cross(b2)))
}

/// A matrix to the 6D form: its first two columns `[a1, a2]`.
pub fn mat3_to_rot6d(rot: Mat3) -> Result<[f32; 6], RotationError> {
    if !rot.is_finite() {
        return Err(RotationError::NonFinite { input: "matrix" });
    }
    let (c0, c1) = (rot.x_axis, rot.y_axis);
    Ok([c0.x, c0.y, c0.z, c1.x, c1.y, c1.z])
}

/// Decodes the pose block of the model output (`params[0..144]`: 24 x 6D, joint 0 the
/// global orientation) into `out`.
pub fn rot6d_pose_to_mat3(
    rot6d_pose: &[f32; 6 * NUM_JOINTS],
    out: &mut [Mat3; NUM_JOINTS],
) -> Result<(), JointRotationError> {
    for (joint, (six, rot)) in rot6d_pose.chunks_exact(6).zip(out.iter_mut()).enumerate() {
        let mut d = [0.0f32; 6];
        d.copy_from_slice(six);
        *rot = rot6d_to_mat3(&d).map_err(|source| JointRotationError { joint, source })?;
    }
    Ok(())
}

/// Axis-angle pose (SMPL's 72 parameters as 24 vectors) to matrices.
pub fn axis_angle_pose_to_mat3(
    pose_axis_angle: &[Vec3; NUM_JOINTS],
    out: &mut [Mat3; NUM_JOINTS],
) -> Result<(), JointRotationError> {
    for (joint, (aa, rot)) in pose_axis_angle.iter().zip(out.iter_mut()).enumerate() {
        *rot = axis_angle_to_mat3(*aa).map_err(|source| JointRotationError { joint, source })?;
    }
    Ok(())
}

/// The rotation nearest to a raw 3x3 matrix in the Frobenius norm (orthogonal
/// Procrustes with the determinant constraint): `U diag(1, 1, d) V^T` from the SVD
/// `M = U S V^T`, `d` making the result proper. For `det M > 0` this is the polar
/// factor; for `det M < 0` the smallest singular direction is flipped instead of
/// returning a reflection. Use it for raw-matrix heads such as the official Fish2Mesh
/// code's (9 values per joint, not orthogonalised).
///
/// The SVD comes from a cyclic Jacobi eigen-decomposition of `M^T M` in f64; the third
/// left vector is `u1 x u2`, so rank-2 input is fine. Errors for rank below 2.
pub fn nearest_rotation(m: Mat3) -> Result<Mat3, RotationError> {
    if !m.is_finite() {
        return Err(RotationError::NonFinite { input: "matrix" });
    }
    let a = m.as_dmat3();
    let scale = a.x_axis.abs().max_element().max(a.y_axis.abs().max_element()).max(a.z_axis.abs().max_element());
    if scale <= 0.0 {
        return Err(RotationError::Degenerate { input: "matrix", reason: "all entries are zero (expected rank >= 2)" });
    }
    // Scaling does not change the rotation; it keeps A^T A well inside f64's range.
    let a = a * (1.0 / scale);
    let (eigenvalues, v) = symmetric_eigen(a.transpose() * a);
    let sigma1 = libm::sqrt(eigenvalues[0].max(0.0));
    let sigma2 = libm::sqrt(eigenvalues[1].max(0.0));
    if sigma2 <= 1e-6 * sigma1 {
        return Err(RotationError::Degenerate { input: "matrix", reason: "rank below 2 (expected two non-zero singular values)" });
    }
    let (v1, v2, v3) = (v.x_axis, v.y_axis, v.z_axis);
    let u1 = (a * v1).normalize();
    let w2 = a * v2;
    let u2 = (w2 - u1 * u1.dot(w2)).normalize();
    let u3 = u1.cross(u2);
    // det [u1 u2 u3] = +1; pick the sign of v3 so that det V = +1 too.
    let v3 = if v1.cross(v2).dot(v3) < 0.0 { -v3 } else { v3 };
    let r = DMat3::from_cols(u1, u2, u3) * DMat3::from_cols(v1, v2, v3).transpose();
    if !r.is_finite() {
        return Err(RotationError::Degenerate { input: "matrix", reason: "SVD did not converge to finite values" });
    }
    Ok(r.as_mat3())
}

/// Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations.
/// Returns the eigenvalues in descending order and the eigenvectors as the matching
/// columns of an orthonormal matrix.
fn symmetric_eigen(s: DMat3) -> ([f64; 3], DMat3) {
    // a[row][col], v[row][col].
    let mut a = s.transpose().to_cols_array_2d();
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    const PAIRS: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];
    for _sweep in 0..32 {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        let diag = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2];
        if off <= 1e-34 * diag || off == 0.0 {
            break;
        }
        for &(p, q) in &PAIRS {
            let apq = a[p][q];
            if apq == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
            let t = libm::copysign(1.0, theta) / (libm::fabs(theta) + libm::sqrt(theta * theta + 1.0));
            let c = 1.0 / libm::sqrt(t * t + 1.0);
            let s = t * c;
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * rp[k] - s * rq[k];
                a[q][k] = s * rp[k] + c * rq[k];
            }
            for row in v.iter_mut() {
                let (vkp, vkq) = (row[p], row[q]);
                row[p] = c * vkp - s * vkq;
                row[q] = s * vkp + c * vkq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    let lambda = [a[0][0], a[1][1], a[2][2]];
    order.sort_unstable_by(|&i, &j| lambda[j].total_cmp(&lambda[i]));
    let col = |i: usize| DVec3::new(v[0][i], v[1][i], v[2][i]);
    (
        [lambda[order[0]], lambda[order[1]], lambda[order[2]]],
        DMat3::from_cols(col(order[0]), col(order[1]), col(order[2])),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic stream of values in [-1, 1) (xorshift), for property tests.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
        fn vec3(&mut self) -> Vec3 {
            Vec3::new(self.next(), self.next(), self.next())
        }
        fn rotation(&mut self) -> Mat3 {
            axis_angle_to_mat3(self.vec3() * 3.0).unwrap()
        }
    }

    fn max_abs_diff(a: Mat3, b: Mat3) -> f32 {
        (a - b).to_cols_array().iter().fold(0.0f32, |m, x| m.max(x.abs()))
    }

    fn assert_rotation(r: Mat3, tol: f32) {
        assert!(max_abs_diff(r.transpose() * r, Mat3::IDENTITY) < tol, "not orthonormal: {r:?}");
        assert!((r.determinant() - 1.0).abs() < tol, "det {} != 1", r.determinant());
    }

    #[test]
    fn rodrigues_matches_known_rotations() {
        let r = axis_angle_to_mat3(Vec3::new(0.0, 0.0, core::f32::consts::FRAC_PI_2)).unwrap();
        // 90 degrees about z: x -> y.
        assert!((r * Vec3::X - Vec3::Y).length() < 1e-7);
        assert_eq!(axis_angle_to_mat3(Vec3::ZERO).unwrap(), Mat3::IDENTITY);
        let q = glam::Quat::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 1.3);
        let r = axis_angle_to_mat3(Vec3::new(1.0, 2.0, 3.0).normalize() * 1.3).unwrap();
        assert!(max_abs_diff(r, Mat3::from_quat(q)) < 1e-6);
    }

    #[test]
    fn rodrigues_is_continuous_across_the_taylor_switch() {
        let axis = Vec3::new(0.3, -0.5, 0.8).normalize();
        let below = axis_angle_to_dmat3(axis.as_dvec3() * (SMALL_ANGLE_RAD * (1.0 - 1e-9)));
        let above = axis_angle_to_dmat3(axis.as_dvec3() * (SMALL_ANGLE_RAD * (1.0 + 1e-9)));
        let d = (below - above).to_cols_array().iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(d < 1e-12, "jump {d}");
    }

    #[test]
    fn axis_angle_round_trip_including_near_zero_and_near_pi() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let pi = core::f32::consts::PI;
        for i in 0..2000 {
            let axis = rng.vec3().normalize();
            let angle = match i % 4 {
                0 => rng.next().abs() * pi,
                1 => rng.next().abs() * 1e-5,
                2 => pi - rng.next().abs() * 1e-3,
                _ => pi - rng.next().abs() * 1e-6,
            };
            let aa = axis * angle;
            let back = mat3_to_axis_angle(axis_angle_to_mat3(aa).unwrap()).unwrap();
            // Near pi, axis and -axis give the same rotation.
            let d = (back - aa).length().min(if angle > 3.0 { (back + aa).length() } else { f32::MAX });
            assert!(d < 2e-6 * angle.max(1.0), "{aa:?} -> {back:?} ({d})");
            assert!(back.length() <= pi + 1e-6);
        }
        assert_eq!(mat3_to_axis_angle(Mat3::IDENTITY).unwrap(), Vec3::ZERO);
        // Exactly pi about x.
        let back = mat3_to_axis_angle(Mat3::from_diagonal(Vec3::new(1.0, -1.0, -1.0))).unwrap();
        assert!((back.abs() - Vec3::new(pi, 0.0, 0.0)).length() < 1e-6, "{back:?}");
    }

    #[test]
    fn rot6d_round_trip_and_gram_schmidt_contract() {
        let mut rng = Rng(7);
        for _ in 0..1000 {
            let r = rng.rotation();
            let back = rot6d_to_mat3(&mat3_to_rot6d(r).unwrap()).unwrap();
            assert!(max_abs_diff(back, r) < 1e-6);
            // Any raw 6D gives a rotation whose first column is a1's direction and whose
            // second column lies in the a1-a2 plane.
            let raw: [f32; 6] = core::array::from_fn(|_| rng.next());
            let Ok(m) = rot6d_to_mat3(&raw) else { continue };
            assert_rotation(m, 1e-5);
            let a1 = Vec3::new(raw[0], raw[1], raw[2]);
            let a2 = Vec3::new(raw[3], raw[4], raw[5]);
            assert!((m.x_axis - a1.normalize()).length() < 1e-6);
            assert!(m.y_axis.dot(a1.cross(a2)).abs() < 1e-5);
            assert!(m.y_axis.dot(a2) > 0.0);
        }
    }

    #[test]
    fn rot6d_rejects_degenerate_and_non_finite() {
        assert!(matches!(rot6d_to_mat3(&[0.0; 6]), Err(RotationError::Degenerate { .. })));
        assert!(matches!(rot6d_to_mat3(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]), Err(RotationError::Degenerate { .. })));
        assert!(matches!(rot6d_to_mat3(&[f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]), Err(RotationError::NonFinite { .. })));
        assert!(matches!(rot6d_to_mat3(&[1.0, 0.0, 0.0, 0.0, f32::INFINITY, 0.0]), Err(RotationError::NonFinite { .. })));
        assert!(axis_angle_to_mat3(Vec3::new(0.0, f32::NAN, 0.0)).is_err());
        assert!(mat3_to_axis_angle(Mat3::from_diagonal(Vec3::new(1.0, f32::NAN, 1.0))).is_err());
        assert!(nearest_rotation(Mat3::from_diagonal(Vec3::new(1.0, 1.0, f32::INFINITY))).is_err());
        assert!(mat3_to_rot6d(Mat3::from_diagonal(Vec3::splat(f32::NAN))).is_err());
        let mut pose = [0.0f32; 144];
        for j in 0..24 {
            pose[6 * j] = 1.0;
            pose[6 * j + 4] = 1.0;
        }
        let mut out = [Mat3::ZERO; 24];
        rot6d_pose_to_mat3(&pose, &mut out).unwrap();
        assert!(out.iter().all(|r| *r == Mat3::IDENTITY));
        pose[6 * 17 + 2] = f32::NAN;
        assert_eq!(rot6d_pose_to_mat3(&pose, &mut out).unwrap_err().joint, 17);
    }

    #[test]
    fn nearest_rotation_is_the_polar_factor_and_fixes_reflections() {
        let mut rng = Rng(42);
        for i in 0..500 {
            let r = rng.rotation();
            let q = rng.rotation();
            // M = R Q S Q^T with positive singular values: the polar factor is R.
            let s = Vec3::new(0.5 + rng.next().abs(), 0.5 + rng.next().abs(), 0.5 + rng.next().abs());
            let m = r * q * Mat3::from_diagonal(s) * q.transpose();
            let got = nearest_rotation(m).unwrap();
            assert!(max_abs_diff(got, r) < 2e-6, "case {i}: {}", max_abs_diff(got, r));
            // Flipping the smallest singular direction makes det M < 0; the nearest proper
            // rotation is still R.
            let s_min = s.min_element();
            let flip = Vec3::select(s.cmpeq(Vec3::splat(s_min)), -s, s);
            let m = r * q * Mat3::from_diagonal(flip) * q.transpose();
            assert!(m.determinant() < 0.0);
            let got = nearest_rotation(m).unwrap();
            assert_rotation(got, 1e-6);
            // Flipping makes the problem as ill-conditioned as the gap between the two
            // smallest singular values (f32 input rounding / gap).
            let mut sorted = s.to_array();
            sorted.sort_by(f32::total_cmp);
            let tol = 1e-6 + 2e-7 / (sorted[1] - sorted[0]);
            assert!(max_abs_diff(got, r) < tol, "reflection case {i}: {} (tol {tol})", max_abs_diff(got, r));
            // Rotations are fixed points; rank 2 works.
            assert!(max_abs_diff(nearest_rotation(r).unwrap(), r) < 1e-6);
            let rank2 = r * q * Mat3::from_diagonal(Vec3::new(1.0, 0.7, 0.0)) * q.transpose();
            assert!(max_abs_diff(nearest_rotation(rank2).unwrap(), r) < 1e-5);
        }
        assert!(nearest_rotation(Mat3::ZERO).is_err());
        let rank1 = Mat3::from_cols(Vec3::X, Vec3::X * 2.0, Vec3::X * -1.0);
        assert!(matches!(nearest_rotation(rank1), Err(RotationError::Degenerate { .. })));
    }

    #[test]
    fn nearest_rotation_beats_gram_schmidt_on_noisy_input() {
        let mut rng = Rng(3);
        for _ in 0..200 {
            let r = rng.rotation();
            let noise = Mat3::from_cols(rng.vec3(), rng.vec3(), rng.vec3()) * 0.1;
            let m = r + noise;
            let polar = nearest_rotation(m).unwrap();
            let gs = rot6d_to_mat3(&mat3_to_rot6d(m).unwrap()).unwrap();
            let frob = |x: Mat3| (x - m).to_cols_array().iter().map(|v| v * v).sum::<f32>();
            assert!(frob(polar) <= frob(gs) + 1e-6);
        }
    }
}
