//! The mount (camera <-> head extrinsics) and the calibration that binds a lens to a
//! sensor and a mount, with its fingerprint.

use super::*;

/// The camera's mount on the head: `p_in_cam = rotation * p_in_head + translation_m`
/// (`cam_from_head`). `rotation` is a proper rotation (orthonormal, determinant +1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    pub rotation: DMat3,
    pub translation_m: DVec3,
}

/// Tolerance on `R^T R = I` for rotations read from files (6 printed digits pass).
pub const ROTATION_TOLERANCE: f64 = 1e-5;

impl Mount {
    /// Camera frame = head frame.
    pub const IDENTITY: Mount = Mount {
        rotation: DMat3::IDENTITY,
        translation_m: DVec3::ZERO,
    };

    /// From the rows of `R` (`cam_from_head`) and the translation in metres.
    pub fn from_rows(rows: [[f64; 3]; 3], translation_m: [f64; 3]) -> Result<Self, LensError> {
        for r in rows {
            for x in r {
                finite("mount.rotation", x)?;
            }
        }
        for x in translation_m {
            finite("mount.translation_m", x)?;
        }
        let rotation = DMat3::from_cols_array_2d(&rows).transpose();
        let err = (rotation.transpose() * rotation - DMat3::IDENTITY)
            .abs()
            .to_cols_array();
        let worst = err.iter().fold(0.0f64, |a, &b| a.max(b));
        if worst > ROTATION_TOLERANCE {
            return Err(LensError::OutOfRange {
                field: "mount.rotation",
                expected: "an orthonormal matrix (|R^T R - I| <= 1e-5)",
                found: worst,
            });
        }
        let det = rotation.determinant();
        if det < 0.0 {
            return Err(LensError::OutOfRange {
                field: "mount.rotation",
                expected: "a proper rotation (determinant +1, not a reflection)",
                found: det,
            });
        }
        Ok(Self {
            rotation,
            translation_m: DVec3::from_array(translation_m),
        })
    }

    /// From a unit quaternion `[x, y, z, w]` (`cam_from_head`).
    pub fn from_quat_xyzw(q: [f64; 4], translation_m: [f64; 3]) -> Result<Self, LensError> {
        for x in q {
            finite("mount.rotation_xyzw", x)?;
        }
        let q = DQuat::from_array(q);
        let n = q.length();
        if libm::fabs(n - 1.0) > 1e-3 {
            return Err(LensError::OutOfRange {
                field: "mount.rotation_xyzw",
                expected: "a unit quaternion (|q| within 1e-3 of 1)",
                found: n,
            });
        }
        let m = DMat3::from_quat(q / n);
        let c = m.transpose().to_cols_array_2d();
        Self::from_rows(c, translation_m)
    }

    /// `cam_from_head` in f32.
    pub fn cam_from_head(&self) -> glam::Affine3A {
        glam::Affine3A::from_mat3_translation(self.rotation.as_mat3(), self.translation_m.as_vec3())
    }

    /// `head_from_cam` in f32.
    pub fn head_from_cam(&self) -> glam::Affine3A {
        self.cam_from_head().inverse()
    }
}

/// A calibrated camera: sensor size, lens and mount.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub width_px: u32,
    pub height_px: u32,
    pub lens: Lens,
    pub cam_from_head: Mount,
}

impl Calibration {
    pub fn new(
        width_px: u32,
        height_px: u32,
        lens: Lens,
        cam_from_head: Mount,
    ) -> Result<Self, LensError> {
        for (field, v) in [("width_px", width_px), ("height_px", height_px)] {
            if !(2..=MAX_SENSOR_PX).contains(&v) {
                return Err(LensError::OutOfRange {
                    field,
                    expected: "2 to 65534 pixels",
                    found: f64::from(v),
                });
            }
        }
        Ok(Self {
            width_px,
            height_px,
            lens,
            cam_from_head,
        })
    }

    /// A stable 64-bit fingerprint over the canonicalised parameters (FNV-1a 64 over the
    /// little-endian bytes listed in `docs/tables.md`). Tables built for this calibration
    /// carry it; loading a table checks it.
    pub fn fingerprint(&self) -> u64 {
        let mut h = Fnv1a64::new();
        h.bytes(b"f2m.calibration.v1");
        h.u64(u64::from(self.width_px));
        h.u64(u64::from(self.height_px));
        self.lens.hash_into(&mut h);
        let rows = self.cam_from_head.rotation.transpose().to_cols_array();
        h.f64s(&rows);
        h.f64s(&self.cam_from_head.translation_m.to_array());
        h.finish()
    }
}
