//! The head-mounted camera: where it sits relative to the SMPL head joint.
//!
//! The head frame is the posed frame of SMPL joint 15 (at rest: x to the wearer's left,
//! y up, z forward, metres). A camera looking straight ahead with image-up = head-up has
//! OpenCV axes `x = -x_head`, `y = -y_head`, `z = +z_head`; the mount pitches that
//! camera down about its own x axis, then yaws (about its y) and rolls (about its z),
//! and places it `forward_m` ahead of, `up_m` above and `lateral_m` to the left of the
//! head joint. Ranges (drawn uniformly per subject) are in [`MountRanges`] and
//! `docs/synth.md`.

use glam::{Affine3A, Mat3, Vec3};

use super::rng::Pcg32;

/// One subject's mount parameters: offsets and angles that give the camera's pose
/// ([`MountParams::cam_from_head`]); a calibration stores that pose as `lens::Mount`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MountParams {
    pub forward_m: f32,
    pub up_m: f32,
    pub lateral_m: f32,
    pub pitch_down_rad: f32,
    pub yaw_rad: f32,
    pub roll_rad: f32,
}

/// Uniform ranges `(lo, hi)` of the mount parameters.
#[derive(Clone, Copy, Debug)]
pub struct MountRanges {
    pub forward_m: (f32, f32),
    pub up_m: (f32, f32),
    pub lateral_m: (f32, f32),
    pub pitch_down_deg: (f32, f32),
    pub yaw_deg: (f32, f32),
    pub roll_deg: (f32, f32),
}

/// The documented default ranges.
pub const MOUNT_RANGES: MountRanges = MountRanges {
    forward_m: (0.17, 0.24),
    up_m: (0.03, 0.09),
    lateral_m: (-0.01, 0.01),
    pitch_down_deg: (55.0, 80.0),
    yaw_deg: (-5.0, 5.0),
    roll_deg: (-5.0, 5.0),
};

/// How the headset sits differently from its calibration: a per-clip offset (it was
/// put on a little differently) plus a smooth per-frame wobble (it bounces), both in the
/// mount's own parameters. The jittered mount is what renders the frame and what the
/// frame's ground truth records.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MountJitter {
    /// Offsets of forward, up, lateral (m), pitch, yaw, roll (rad).
    pub offset: [f32; 6],
    /// Wobble amplitude, frequency (Hz) and phase per parameter.
    pub amp: [f32; 6],
    pub freq_hz: [f32; 6],
    pub phase_rad: [f32; 6],
}

/// Offsets: up to this much per translation axis (m) and rotation axis (degrees).
pub const JITTER_OFFSET_M: f32 = 0.008;
pub const JITTER_OFFSET_DEG: f32 = 3.0;
/// Wobble amplitudes: up to this much (m, degrees).
pub const JITTER_WOBBLE_M: f32 = 0.002;
pub const JITTER_WOBBLE_DEG: f32 = 0.8;

impl MountJitter {
    pub const NONE: MountJitter = MountJitter {
        offset: [0.0; 6],
        amp: [0.0; 6],
        freq_hz: [0.0; 6],
        phase_rad: [0.0; 6],
    };

    pub fn draw(rng: &mut Pcg32) -> Self {
        let mut j = Self::NONE;
        for k in 0..6 {
            let (off, wob) = if k < 3 {
                (JITTER_OFFSET_M, JITTER_WOBBLE_M)
            } else {
                (JITTER_OFFSET_DEG.to_radians(), JITTER_WOBBLE_DEG.to_radians())
            };
            j.offset[k] = rng.range(-off, off);
            j.amp[k] = rng.range(0.0, wob);
            j.freq_hz[k] = rng.range(0.5, 3.0);
            j.phase_rad[k] = rng.range(0.0, core::f32::consts::TAU);
        }
        j
    }

    /// `m` jittered at `t_s` seconds into the clip.
    pub fn apply(&self, m: &MountParams, t_s: f32) -> MountParams {
        let d = |k: usize| {
            self.offset[k]
                + self.amp[k]
                    * (core::f32::consts::TAU * self.freq_hz[k] * t_s + self.phase_rad[k]).sin()
        };
        MountParams {
            forward_m: m.forward_m + d(0),
            up_m: m.up_m + d(1),
            lateral_m: m.lateral_m + d(2),
            pitch_down_rad: m.pitch_down_rad + d(3),
            yaw_rad: m.yaw_rad + d(4),
            roll_rad: m.roll_rad + d(5),
        }
    }
}

impl MountParams {
    /// Draw a mount within `r`.
    pub fn draw(rng: &mut Pcg32, r: &MountRanges) -> Self {
        Self {
            forward_m: rng.range(r.forward_m.0, r.forward_m.1),
            up_m: rng.range(r.up_m.0, r.up_m.1),
            lateral_m: rng.range(r.lateral_m.0, r.lateral_m.1),
            pitch_down_rad: rng
                .range(r.pitch_down_deg.0, r.pitch_down_deg.1)
                .to_radians(),
            yaw_rad: rng.range(r.yaw_deg.0, r.yaw_deg.1).to_radians(),
            roll_rad: rng.range(r.roll_deg.0, r.roll_deg.1).to_radians(),
        }
    }

    /// The camera's pose in the head frame (maps camera coordinates to head coordinates).
    pub fn head_from_cam(&self) -> Affine3A {
        let forward_cam_in_head = Mat3::from_diagonal(Vec3::new(-1.0, -1.0, 1.0));
        // Pitch down: the optical axis turns towards the camera's +y (image down).
        let rot = forward_cam_in_head
            * Mat3::from_rotation_x(-self.pitch_down_rad)
            * Mat3::from_rotation_y(self.yaw_rad)
            * Mat3::from_rotation_z(self.roll_rad);
        Affine3A::from_mat3_translation(rot, Vec3::new(self.lateral_m, self.up_m, self.forward_m))
    }

    /// Head coordinates to camera coordinates.
    pub fn cam_from_head(&self) -> Affine3A {
        self.head_from_cam().inverse()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_mount_looks_down_at_the_pitch() {
        let m = MountParams {
            forward_m: 0.1,
            up_m: 0.05,
            lateral_m: 0.0,
            pitch_down_rad: 70f32.to_radians(),
            yaw_rad: 0.0,
            roll_rad: 0.0,
        };
        let h = m.head_from_cam();
        let axis_in_head = h.transform_vector3(Vec3::Z);
        // Forward (+z_head) and down (-y_head), 70 degrees below the horizon.
        assert!((axis_in_head.y + 70f32.to_radians().sin()).abs() < 1e-6);
        assert!((axis_in_head.z - 70f32.to_radians().cos()).abs() < 1e-6);
        assert!(axis_in_head.x.abs() < 1e-6);
        // Image right is the wearer's right (-x_head).
        assert!((h.transform_vector3(Vec3::X) - Vec3::NEG_X).length() < 1e-6);
        // The camera centre is where the mount puts it.
        assert!((h.transform_point3(Vec3::ZERO) - Vec3::new(0.0, 0.05, 0.1)).length() < 1e-6);
        let round = m.cam_from_head() * h;
        assert!(round.matrix3.abs_diff_eq(glam::Mat3A::IDENTITY, 1e-6));
    }

    #[test]
    fn jitter_stays_within_a_few_degrees_and_a_centimetre() {
        let m = MountParams::draw(&mut Pcg32::new(1), &MOUNT_RANGES);
        let mut rng = Pcg32::new(2);
        let mut moved = false;
        for _ in 0..200 {
            let j = MountJitter::draw(&mut rng);
            for f in 0..60 {
                let q = j.apply(&m, f as f32 / 30.0);
                let dt = Vec3::new(q.forward_m - m.forward_m, q.up_m - m.up_m, q.lateral_m - m.lateral_m);
                assert!(dt.abs().max_element() <= JITTER_OFFSET_M + JITTER_WOBBLE_M + 1e-6);
                for (a, b) in [(q.pitch_down_rad, m.pitch_down_rad), (q.yaw_rad, m.yaw_rad), (q.roll_rad, m.roll_rad)] {
                    assert!((a - b).abs().to_degrees() <= JITTER_OFFSET_DEG + JITTER_WOBBLE_DEG + 1e-4);
                }
                moved |= dt.length() > 0.005;
            }
        }
        assert!(moved);
        assert_eq!(MountJitter::NONE.apply(&m, 1.0), m);
    }
}
