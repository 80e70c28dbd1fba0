//! Causal temporal smoothing of poses: the One Euro filter (Casiez, Roussel, Vogel,
//! CHI 2012) on joint positions and on rotations.
//!
//! Contract:
//! - Causal: each output depends on the current and past inputs only; one sample of
//!   state per channel, no lookahead, so it adds no latency beyond its own lag.
//! - `no_std`, no allocation: all state is in fixed arrays inside [`PoseFilter`].
//! - Time comes from the samples' timestamps (`ts_ns`, e.g. `ts_capture_ns`), so a
//!   dropped frame is a longer step, not a wrong one. A step of zero, a step backwards, or
//!   one longer than [`FilterParams::reset_gap_ns`] restarts the filter at the new sample
//!   (the output is the input), as does [`PoseFilter::reset`].
//! - Positions: one filter per joint on the 3-vector, its cutoff driven by the joint's
//!   filtered speed `|dx/dt|` (m/s): `f_c = min_cutoff_hz + beta * speed`.
//! - Rotations: quaternions `[x, y, z, w]`. The input is first flipped to the hemisphere
//!   of the previous output (`q` and `-q` are the same rotation; without this a sign flip
//!   would be smoothed as a half-turn), then filtered as a 4-vector with the cutoff driven
//!   by `|dq/dt|` (about half the angular speed in rad/s for small steps) and normalised,
//!   so outputs are unit quaternions that never jump sign.
//!
//! Per the reference: `alpha = 1 / (1 + tau / T_e)`, `tau = 1 / (2 pi f_c)`, the derivative
//! is taken against the last *filtered* value and smoothed with `d_cutoff_hz`.

use glam::{Quat, Vec3, Vec4};

/// Channels per pose: the 24 SMPL joints.
pub const CHANNELS: usize = 24;

/// One Euro parameters of one kind of channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OneEuroParams {
    /// Cutoff at rest, Hz: lower smooths more (and lags more when slow).
    pub min_cutoff_hz: f32,
    /// Cutoff increase per unit of speed (Hz per m/s for positions, Hz per 1/s of
    /// quaternion rate for rotations): higher lags less when fast.
    pub beta: f32,
    /// Cutoff of the derivative's own smoothing, Hz.
    pub d_cutoff_hz: f32,
}

impl OneEuroParams {
    /// Whether the values can drive the filter (finite, cutoffs > 0, beta >= 0).
    pub fn is_valid(&self) -> bool {
        self.min_cutoff_hz.is_finite()
            && self.min_cutoff_hz > 0.0
            && self.beta.is_finite()
            && self.beta >= 0.0
            && self.d_cutoff_hz.is_finite()
            && self.d_cutoff_hz > 0.0
    }
}

/// Parameters of a [`PoseFilter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterParams {
    pub joints: OneEuroParams,
    pub rotations: OneEuroParams,
    /// A step longer than this restarts the filter (a camera that was gone, a new clip).
    pub reset_gap_ns: u64,
}

impl FilterParams {
    /// The defaults of the OSC links (`docs/interop.md`): chosen on 30 fps synthetic clips
    /// of validation subjects (`f2m eval --filter`) for at least halving the joint jitter
    /// with the least MPJPE cost; the test-split clip of `tools/tests/filter_eval.rs`
    /// checks them.
    pub const DEFAULT: FilterParams = FilterParams {
        joints: OneEuroParams { min_cutoff_hz: 2.5, beta: 3.0, d_cutoff_hz: 1.0 },
        rotations: OneEuroParams { min_cutoff_hz: 1.5, beta: 0.5, d_cutoff_hz: 1.0 },
        reset_gap_ns: 500_000_000,
    };
}

impl Default for FilterParams {
    fn default() -> Self {
        FilterParams::DEFAULT
    }
}

/// Invalid filter parameters: which and what is expected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("filter parameters `{which}`: expected finite min_cutoff_hz > 0, beta >= 0, d_cutoff_hz > 0")]
pub struct ParamsError {
    pub which: &'static str,
}

fn alpha(cutoff_hz: f32, dt_s: f32) -> f32 {
    let tau = 1.0 / (2.0 * core::f32::consts::PI * cutoff_hz);
    1.0 / (1.0 + tau / dt_s)
}

/// The smoothing state of a pose: 24 joint positions and 24 rotations.
#[derive(Debug, Clone)]
pub struct PoseFilter {
    params: FilterParams,
    last_ts_ns: Option<u64>,
    x_hat: [Vec3; CHANNELS],
    dx_hat: [Vec3; CHANNELS],
    q_hat: [Vec4; CHANNELS],
    dq_hat: [Vec4; CHANNELS],
}

impl PoseFilter {
    pub fn new(params: FilterParams) -> Result<PoseFilter, ParamsError> {
        if !params.joints.is_valid() {
            return Err(ParamsError { which: "joints" });
        }
        if !params.rotations.is_valid() {
            return Err(ParamsError { which: "rotations" });
        }
        Ok(PoseFilter {
            params,
            last_ts_ns: None,
            x_hat: [Vec3::ZERO; CHANNELS],
            dx_hat: [Vec3::ZERO; CHANNELS],
            q_hat: [Vec4::W; CHANNELS],
            dq_hat: [Vec4::ZERO; CHANNELS],
        })
    }

    pub fn params(&self) -> &FilterParams {
        &self.params
    }

    /// Forget the past: the next sample passes through unchanged.
    pub fn reset(&mut self) {
        self.last_ts_ns = None;
    }

    /// The step to the previous sample in seconds, or `None` when the filter restarts.
    fn step_s(&mut self, ts_ns: u64) -> Option<f32> {
        let prev = self.last_ts_ns.replace(ts_ns)?;
        let dt_ns = ts_ns.checked_sub(prev)?;
        if dt_ns == 0 || dt_ns > self.params.reset_gap_ns {
            return None;
        }
        Some(dt_ns as f32 * 1e-9)
    }

    /// Filters one sample in place: `joints_m` (any fixed frame, metres) and, when given,
    /// `rotations` (`[x, y, z, w]`, any sign; written back unit and sign-continuous).
    /// Non-finite inputs restart the filter at the next sample and pass through (the
    /// caller's value checks report them).
    pub fn apply(
        &mut self,
        ts_ns: u64,
        joints_m: &mut [[f32; 3]; CHANNELS],
        rotations: Option<&mut [[f32; 4]; CHANNELS]>,
    ) {
        let finite = joints_m.iter().flatten().all(|v| v.is_finite())
            && rotations.as_ref().is_none_or(|r| r.iter().flatten().all(|v| v.is_finite()));
        if !finite {
            self.last_ts_ns = None;
            return;
        }
        let step = self.step_s(ts_ns);
        let (pj, pr) = (self.params.joints, self.params.rotations);
        for (j, x) in joints_m.iter_mut().enumerate() {
            let v = Vec3::from_array(*x);
            let out = match step {
                None => {
                    self.dx_hat[j] = Vec3::ZERO;
                    v
                }
                Some(dt) => {
                    let dx = (v - self.x_hat[j]) / dt;
                    let dx_hat = self.dx_hat[j].lerp(dx, alpha(pj.d_cutoff_hz, dt));
                    self.dx_hat[j] = dx_hat;
                    let cutoff = pj.min_cutoff_hz + pj.beta * dx_hat.length();
                    self.x_hat[j].lerp(v, alpha(cutoff, dt))
                }
            };
            self.x_hat[j] = out;
            *x = out.to_array();
        }
        let Some(rotations) = rotations else {
            return;
        };
        for (j, q) in rotations.iter_mut().enumerate() {
            let mut v = Vec4::from_array(*q).normalize_or(Vec4::W);
            let out = match step {
                None => {
                    if v.w < 0.0 {
                        v = -v;
                    }
                    self.dq_hat[j] = Vec4::ZERO;
                    v
                }
                Some(dt) => {
                    if v.dot(self.q_hat[j]) < 0.0 {
                        v = -v;
                    }
                    let dq = (v - self.q_hat[j]) / dt;
                    let dq_hat = self.dq_hat[j].lerp(dq, alpha(pr.d_cutoff_hz, dt));
                    self.dq_hat[j] = dq_hat;
                    let cutoff = pr.min_cutoff_hz + pr.beta * dq_hat.length();
                    self.q_hat[j].lerp(v, alpha(cutoff, dt)).normalize_or(v)
                }
            };
            self.q_hat[j] = out;
            *q = out.to_array();
        }
    }

    /// [`PoseFilter::apply`] on a link pose: its head-frame joints and rotations.
    pub fn apply_link_pose(&mut self, pose: &mut crate::link::LinkPose) {
        let ts = pose.ts_capture_ns;
        self.apply(ts, &mut pose.joints_in_head_m, pose.rotations.as_mut());
    }
}

/// A unit quaternion from a filter output (helper for callers working in glam).
pub fn quat(xyzw: [f32; 4]) -> Quat {
    Quat::from_array(xyzw).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME_NS: u64 = 33_333_333;

    fn joints(v: f32) -> [[f32; 3]; CHANNELS] {
        [[v, -v, 0.5 * v]; CHANNELS]
    }

    #[test]
    fn first_sample_passes_through_and_constant_stays_constant() {
        let mut f = PoseFilter::new(FilterParams::DEFAULT).unwrap();
        for i in 0..50 {
            let mut j = joints(0.3);
            let mut r = [[0.0, 0.0, 0.6, 0.8]; CHANNELS];
            f.apply(i * FRAME_NS, &mut j, Some(&mut r));
            for (a, b) in j.iter().flatten().zip(joints(0.3).iter().flatten()) {
                assert!((a - b).abs() < 1e-6);
            }
            assert!((r[5][2] - 0.6).abs() < 1e-6 && (r[5][3] - 0.8).abs() < 1e-6);
        }
    }

    #[test]
    fn noise_is_reduced_and_a_step_is_followed() {
        let mut f = PoseFilter::new(FilterParams::DEFAULT).unwrap();
        // Alternating +-1 cm noise on a constant: the output moves far less.
        let mut max_dev = 0.0f32;
        for i in 0..60u64 {
            let n = if i % 2 == 0 { 0.01 } else { -0.01 };
            let mut j = joints(n);
            f.apply(i * FRAME_NS, &mut j, None);
            if i > 10 {
                max_dev = max_dev.max(j[0][0].abs());
            }
        }
        assert!(max_dev < 0.004, "{max_dev}");
        // A 20 cm step: within 1 cm after half a second.
        let mut last = 0.0;
        for i in 60..75u64 {
            let mut j = joints(0.2);
            f.apply(i * FRAME_NS, &mut j, None);
            last = j[0][0];
        }
        assert!((last - 0.2).abs() < 0.01, "{last}");
    }

    #[test]
    fn quaternions_stay_unit_and_sign_continuous() {
        let mut f = PoseFilter::new(FilterParams::DEFAULT).unwrap();
        let mut prev = Vec4::W;
        for i in 0..100u64 {
            let angle = 0.05 * i as f32;
            let q = Quat::from_rotation_y(angle);
            // Every other input sent with the opposite sign.
            let s = if i % 2 == 0 { 1.0 } else { -1.0 };
            let mut r = [(Vec4::from(q) * s).to_array(); CHANNELS];
            let mut j = joints(0.0);
            f.apply(i * FRAME_NS, &mut j, Some(&mut r));
            let out = Vec4::from_array(r[3]);
            assert!((out.length() - 1.0).abs() < 1e-5);
            if i > 0 {
                assert!(out.dot(prev) > 0.99, "frame {i}: jump {out:?} after {prev:?}");
            }
            prev = out;
            // The output lags but stays close to the rotation.
            let angle_err = quat(r[3]).angle_between(q);
            assert!(angle_err < 0.2, "frame {i}: {angle_err} rad");
        }
    }

    #[test]
    fn gaps_and_time_going_back_restart_the_filter() {
        let mut f = PoseFilter::new(FilterParams::DEFAULT).unwrap();
        let mut j = joints(0.0);
        f.apply(0, &mut j, None);
        let mut j = joints(1.0);
        f.apply(FRAME_NS, &mut j, None);
        assert!(j[0][0] < 0.9);
        let mut j = joints(2.0);
        f.apply(FRAME_NS + 1_000_000_000, &mut j, None);
        assert_eq!(j[0][0], 2.0);
        let mut j = joints(3.0);
        f.apply(5, &mut j, None);
        assert_eq!(j[0][0], 3.0);
        let mut j = joints(f32::NAN);
        f.apply(6, &mut j, None);
        let mut j = joints(4.0);
        f.apply(7, &mut j, None);
        assert_eq!(j[0][0], 4.0);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut p = FilterParams::DEFAULT;
        p.rotations.min_cutoff_hz = 0.0;
        assert_eq!(PoseFilter::new(p).err(), Some(ParamsError { which: "rotations" }));
        let mut p = FilterParams::DEFAULT;
        p.joints.beta = f32::NAN;
        assert_eq!(PoseFilter::new(p).err(), Some(ParamsError { which: "joints" }));
    }
}
