//! Accuracy metrics as the field computes them: MPJPE and PA-MPJPE (also used for
//! vertices: MPVPE, PA-MPVPE).
//!
//! Contract:
//! - Errors are mean Euclidean distances in the units of the inputs (metres here).
//! - PA-* aligns the prediction to the ground truth per frame with the similarity
//!   transform (rotation, **scale**, translation) that minimises the squared error, with
//!   the reflection fix (the rotation is proper, det = +1): the 4D-Humans
//!   `compute_similarity_transform` (Umeyama). The official Fish2Mesh code aligns without
//!   scale; we follow the field.
//! - The rotation comes from Horn's quaternion method: the eigenvector of the largest
//!   eigenvalue of a symmetric 4x4 matrix (Jacobi iterations, f64). Over proper rotations
//!   it maximises the same objective as the SVD with the determinant fix, so the two
//!   agree (`tests/tests/procrustes_golden.rs` checks against the 4D-Humans formula).
//! - No allocation; inputs are slices of points of equal length.

use glam::{DMat3, DQuat, DVec3, Vec3};

/// Mean per-point error without alignment.
pub fn mpjpe(pred: &[Vec3], gt: &[Vec3]) -> f64 {
    let n = pred.len().min(gt.len());
    if n == 0 {
        return f64::NAN;
    }
    let s: f64 = pred.iter().zip(gt).map(|(p, g)| (p.as_dvec3() - g.as_dvec3()).length()).sum();
    s / n as f64
}

/// The similarity transform `y ~ s R x + t` aligning `x` (prediction) to `y` (ground
/// truth).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: DMat3,
    pub translation: DVec3,
}

impl Similarity {
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.translation
    }
}

/// Umeyama / 4D-Humans similarity alignment with scale and reflection fix.
pub fn similarity_transform(x: &[Vec3], y: &[Vec3]) -> Similarity {
    let n = x.len().min(y.len());
    if n == 0 {
        return Similarity { scale: 1.0, rotation: DMat3::IDENTITY, translation: DVec3::ZERO };
    }
    let inv = 1.0 / n as f64;
    let mx = x[..n].iter().fold(DVec3::ZERO, |a, p| a + p.as_dvec3()) * inv;
    let my = y[..n].iter().fold(DVec3::ZERO, |a, p| a + p.as_dvec3()) * inv;
    // Cross-covariance entries S_ab = sum x_a y_b over centred points; variance of x.
    let mut s = [[0.0f64; 3]; 3];
    let mut var_x = 0.0;
    for i in 0..n {
        let a = x[i].as_dvec3() - mx;
        let b = y[i].as_dvec3() - my;
        var_x += a.length_squared();
        let aa = a.to_array();
        let bb = b.to_array();
        for r in 0..3 {
            for c in 0..3 {
                s[r][c] += aa[r] * bb[c];
            }
        }
    }
    let (sxx, sxy, sxz) = (s[0][0], s[0][1], s[0][2]);
    let (syx, syy, syz) = (s[1][0], s[1][1], s[1][2]);
    let (szx, szy, szz) = (s[2][0], s[2][1], s[2][2]);
    // Horn (1987), quaternion (w, x, y, z).
    let nmat = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let q = largest_eigenvector4(nmat);
    let quat = DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize();
    let rotation = DMat3::from_quat(quat);
    // Optimal scale for this rotation: sum y.(R x) / sum |x|^2.
    let mut num = 0.0;
    for i in 0..n {
        let a = x[i].as_dvec3() - mx;
        let b = y[i].as_dvec3() - my;
        num += b.dot(rotation * a);
    }
    let scale = if var_x > 0.0 { num / var_x } else { 1.0 };
    let translation = my - scale * (rotation * mx);
    Similarity { scale, rotation, translation }
}

/// Mean per-point error after per-frame similarity alignment.
pub fn pa_mpjpe(pred: &[Vec3], gt: &[Vec3]) -> f64 {
    let n = pred.len().min(gt.len());
    if n == 0 {
        return f64::NAN;
    }
    let t = similarity_transform(&pred[..n], &gt[..n]);
    let s: f64 = pred[..n]
        .iter()
        .zip(&gt[..n])
        .map(|(p, g)| (t.apply(p.as_dvec3()) - g.as_dvec3()).length())
        .sum();
    s / n as f64
}

/// Per-point errors after alignment, into `out` (for per-joint statistics).
pub fn pa_errors(pred: &[Vec3], gt: &[Vec3], out: &mut [f64]) {
    let n = pred.len().min(gt.len()).min(out.len());
    let t = similarity_transform(&pred[..n], &gt[..n]);
    for i in 0..n {
        out[i] = (t.apply(pred[i].as_dvec3()) - gt[i].as_dvec3()).length();
    }
}

/// Eigenvector of the largest eigenvalue of a symmetric 4x4 matrix (cyclic Jacobi).
fn largest_eigenvector4(mut a: [[f64; 4]; 4]) -> [f64; 4] {
    let mut v = [[0.0f64; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..64 {
        let mut off = 0.0;
        for p in 0..4 {
            for q in p + 1..4 {
                off += a[p][q] * a[p][q];
            }
        }
        if off < 1e-30 {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let akp = a[k][p];
                    let akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let apk = a[p][k];
                    let aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let vkp = row[p];
                    let vkq = row[q];
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut best = 0;
    for i in 1..4 {
        if a[i][i] > a[best][best] {
            best = i;
        }
    }
    [v[0][best], v[1][best], v[2][best], v[3][best]]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts() -> Vec<Vec3> {
        let mut s = 12345u32;
        let mut r = || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) - 0.5
        };
        (0..24).map(|_| Vec3::new(r(), r(), r())).collect()
    }

    #[test]
    fn recovers_a_known_similarity() {
        let x = pts();
        let rot = DMat3::from_quat(DQuat::from_axis_angle(DVec3::new(0.3, -1.0, 0.5).normalize(), 2.1));
        let y: Vec<Vec3> = x
            .iter()
            .map(|p| (1.7 * (rot * p.as_dvec3()) + DVec3::new(0.1, -2.0, 3.0)).as_vec3())
            .collect();
        let t = similarity_transform(&x, &y);
        assert!((t.scale - 1.7).abs() < 1e-5, "scale {}", t.scale);
        assert!(pa_mpjpe(&x, &y) < 1e-5);
        assert!(mpjpe(&x, &y) > 0.5);
    }

    #[test]
    fn reflection_is_not_used() {
        // A mirrored cloud cannot be aligned by a proper rotation: error stays large.
        let x = pts();
        let y: Vec<Vec3> = x.iter().map(|p| Vec3::new(-p.x, p.y, p.z)).collect();
        let t = similarity_transform(&x, &y);
        assert!((t.rotation.determinant() - 1.0).abs() < 1e-9);
        assert!(pa_mpjpe(&x, &y) > 0.01);
    }
}
