//! The pose prior: daily-activity clips of SMPL body poses, smooth in time.
//!
//! A clip is a sequence of activity segments (1.5-4 s each) that cross-fade into each
//! other over [`FADE_S`]. Each segment draws its own style (amplitudes, which arm
//! reaches, where the head looks) when it starts; within it the pose is a smooth
//! function of time (gait phase for walking, slow sinusoids elsewhere). On top come a
//! per-clip static offset and a smooth per-joint wobble (sums of low-frequency
//! sinusoids), then every angle is clamped to the joint's limits ([`LIMITS_DEG`]).
//!
//! Joint angles are per-joint Euler parameters `(x, y, z)` in radians, composed as
//! `R = Rx(x) Ry(y) Rz(z)` in the parent's frame (SMPL's body axes at rest: x to the
//! body's left, y up, z forward). Entry 0 is the pelvis's tilt in the world
//! (`x` forward lean, `z` side lean); the heading about the world's up axis and the
//! walked path are kept apart in [`PoseSample`]. Poses are written for the left side
//! and mirrored (`(x, y, z) -> (x, -y, -z)`) for the right. The documented ranges are
//! in `docs/synth.md`.

use glam::Mat3;

pub use f2m_runtime::smpl::NUM_JOINTS;

use super::rng::Pcg32;

/// Seconds over which one activity fades into the next.
pub const FADE_S: f32 = 0.6;

/// SMPL joint indices used by the prior.
pub mod j {
    pub const PELVIS: usize = 0;
    pub const L_HIP: usize = 1;
    pub const R_HIP: usize = 2;
    pub const SPINE1: usize = 3;
    pub const L_KNEE: usize = 4;
    pub const R_KNEE: usize = 5;
    pub const SPINE2: usize = 6;
    pub const L_ANKLE: usize = 7;
    pub const R_ANKLE: usize = 8;
    pub const SPINE3: usize = 9;
    pub const L_FOOT: usize = 10;
    pub const R_FOOT: usize = 11;
    pub const NECK: usize = 12;
    pub const L_COLLAR: usize = 13;
    pub const R_COLLAR: usize = 14;
    pub const HEAD: usize = 15;
    pub const L_SHOULDER: usize = 16;
    pub const R_SHOULDER: usize = 17;
    pub const L_ELBOW: usize = 18;
    pub const R_ELBOW: usize = 19;
    pub const L_WRIST: usize = 20;
    pub const R_WRIST: usize = 21;
    pub const L_HAND: usize = 22;
    pub const R_HAND: usize = 23;
}

/// For each joint its mirror partner (itself for joints on the midline).
pub const MIRROR: [usize; NUM_JOINTS] = [
    0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22,
];

/// Joint limits in degrees, `[x_min, x_max, y_min, y_max, z_min, z_max]`, for the
/// midline and the left joints; right joints use the mirror (`y`, `z` negated).
pub const LIMITS_DEG: [[f32; 6]; NUM_JOINTS] = {
    let mut l = [[0.0f32; 6]; NUM_JOINTS];
    l[j::PELVIS] = [-30.0, 75.0, 0.0, 0.0, -20.0, 20.0];
    l[j::L_HIP] = [-135.0, 40.0, -40.0, 40.0, -20.0, 50.0];
    l[j::L_KNEE] = [0.0, 150.0, -10.0, 10.0, -8.0, 8.0];
    l[j::L_ANKLE] = [-35.0, 50.0, -20.0, 20.0, -20.0, 20.0];
    l[j::L_FOOT] = [-30.0, 30.0, -5.0, 5.0, -5.0, 5.0];
    l[j::SPINE1] = [-20.0, 45.0, -25.0, 25.0, -20.0, 20.0];
    l[j::SPINE2] = [-20.0, 45.0, -25.0, 25.0, -20.0, 20.0];
    l[j::SPINE3] = [-20.0, 45.0, -25.0, 25.0, -20.0, 20.0];
    l[j::NECK] = [-40.0, 50.0, -50.0, 50.0, -25.0, 25.0];
    l[j::HEAD] = [-40.0, 40.0, -40.0, 40.0, -20.0, 20.0];
    l[j::L_COLLAR] = [-15.0, 15.0, -20.0, 20.0, -15.0, 20.0];
    l[j::L_SHOULDER] = [-170.0, 60.0, -90.0, 90.0, -95.0, 60.0];
    l[j::L_ELBOW] = [-80.0, 80.0, -150.0, 0.0, -10.0, 10.0];
    l[j::L_WRIST] = [-60.0, 60.0, -60.0, 60.0, -70.0, 70.0];
    l[j::L_HAND] = [-20.0, 20.0, -20.0, 20.0, -20.0, 20.0];
    // Right side: the mirror of the left.
    let pairs = [
        (1, 2),
        (4, 5),
        (7, 8),
        (10, 11),
        (13, 14),
        (16, 17),
        (18, 19),
        (20, 21),
        (22, 23),
    ];
    let mut p = 0;
    while p < pairs.len() {
        let (a, b) = pairs[p];
        let s = l[a];
        l[b] = [s[0], s[1], -s[3], -s[2], -s[5], -s[4]];
        p += 1;
    }
    l
};

/// The daily activities the prior covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activity {
    Stand,
    Walk,
    Sit,
    Squat,
    BendForward,
    Reach,
    ArmsCrossed,
    HandsToFace,
    /// Leaning back and looking up: the legs leave the view.
    LookUp,
    /// Looking down at the hands held in front of the belly (a phone, a tool).
    LookAtHands,
    /// One hand raised in front of the face, close to the lens (waving at it,
    /// adjusting the headset).
    HandNearLens,
}

impl Activity {
    pub const ALL: [Activity; 11] = [
        Activity::Stand,
        Activity::Walk,
        Activity::Sit,
        Activity::Squat,
        Activity::BendForward,
        Activity::Reach,
        Activity::ArmsCrossed,
        Activity::HandsToFace,
        Activity::LookUp,
        Activity::LookAtHands,
        Activity::HandNearLens,
    ];
    /// Relative frequencies of the activities (documented in `docs/synth.md`).
    pub const WEIGHTS: [f32; 11] = [1.0, 1.5, 1.0, 0.6, 0.7, 1.0, 0.5, 0.6, 0.5, 0.8, 0.45];

    pub fn name(self) -> &'static str {
        match self {
            Activity::Stand => "stand",
            Activity::Walk => "walk",
            Activity::Sit => "sit",
            Activity::Squat => "squat",
            Activity::BendForward => "bend_forward",
            Activity::Reach => "reach",
            Activity::ArmsCrossed => "arms_crossed",
            Activity::HandsToFace => "hands_to_face",
            Activity::LookUp => "look_up",
            Activity::LookAtHands => "look_at_hands",
            Activity::HandNearLens => "hand_near_lens",
        }
    }
}

/// Euler parameters of all joints, radians.
pub type Angles = [[f32; 3]; NUM_JOINTS];

/// One activity segment with its drawn style.
#[derive(Clone, Copy, Debug)]
struct Segment {
    activity: Activity,
    start_s: f32,
    end_s: f32,
    /// Style parameters in `[0, 1)`, read by the activity's pose function.
    s: [f32; 12],
    /// Which side leads (reaching arm, etc.): `false` left, `true` right.
    right: bool,
    /// Both arms (reach, hands to face).
    both: bool,
    /// Head roll (tilt towards a shoulder) for the segment, radians.
    roll_rad: f32,
}

/// A smooth wobble: two sinusoids per joint axis.
#[derive(Clone, Copy, Debug, Default)]
struct Wobble {
    amp_rad: [f32; 2],
    freq_hz: [f32; 2],
    phase_rad: [f32; 2],
}

impl Wobble {
    fn new(rng: &mut Pcg32, sigma_rad: f32) -> Self {
        let a = sigma_rad * core::f32::consts::FRAC_1_SQRT_2 * 1.41;
        Self {
            amp_rad: [a * rng.range(0.5, 1.0), a * rng.range(0.3, 0.8)],
            freq_hz: [rng.range(0.1, 0.35), rng.range(0.35, 0.8)],
            phase_rad: [
                rng.range(0.0, core::f32::consts::TAU),
                rng.range(0.0, core::f32::consts::TAU),
            ],
        }
    }
    #[inline]
    fn at(&self, t_s: f32) -> f32 {
        let tau = core::f32::consts::TAU;
        self.amp_rad[0] * (tau * self.freq_hz[0] * t_s + self.phase_rad[0]).sin()
            + self.amp_rad[1] * (tau * self.freq_hz[1] * t_s + self.phase_rad[1]).sin()
    }
}

/// Static and temporal noise sigmas per joint, degrees `(static, temporal)`.
fn noise_sigma_deg(joint: usize, axis: usize) -> (f32, f32) {
    match joint {
        j::PELVIS => (2.0, 1.5),
        j::NECK | j::HEAD => {
            if axis == 1 {
                (6.0, 14.0) // looking around
            } else {
                (4.0, 6.0)
            }
        }
        j::SPINE1 | j::SPINE2 | j::SPINE3 => (2.5, 2.0),
        j::L_SHOULDER | j::R_SHOULDER => (6.0, 5.0),
        j::L_ELBOW | j::R_ELBOW => (6.0, 5.0),
        j::L_WRIST | j::R_WRIST => (10.0, 8.0),
        j::L_HIP | j::R_HIP => (3.0, 2.0),
        j::L_KNEE | j::R_KNEE => (3.0, 2.0),
        _ => (3.0, 2.0),
    }
}

/// One frame's body pose from the prior.
#[derive(Clone, Copy, Debug)]
pub struct PoseSample {
    /// Local joint angles (entry 0: pelvis tilt, not the heading).
    pub angles: Angles,
    /// Heading about the world's up axis, radians.
    pub heading_rad: f32,
    /// Pelvis position on the floor plane (world x, z), metres.
    pub path_xz_m: [f32; 2],
    /// The dominant activity at this instant.
    pub activity: Activity,
}

/// A clip's motion: draws segments as time advances, frame by frame.
pub struct Clip {
    rng: Pcg32,
    cur: Segment,
    next: Segment,
    offset_rad: Angles,
    wobble: [[Wobble; 3]; NUM_JOINTS],
    gait_phase_rad: f32,
    heading_rad: f32,
    heading_rate_rad_s: f32,
    path_xz_m: [f32; 2],
    last_t_s: f32,
}

impl Clip {
    /// A new clip; `rng` is the clip's own stream.
    pub fn new(mut rng: Pcg32) -> Self {
        let mut offset_rad = [[0.0f32; 3]; NUM_JOINTS];
        let mut wobble = [[Wobble::default(); 3]; NUM_JOINTS];
        for (jn, (off, wob)) in offset_rad.iter_mut().zip(wobble.iter_mut()).enumerate() {
            for axis in 0..3 {
                let (s_deg, t_deg) = noise_sigma_deg(jn, axis);
                off[axis] = rng.normal_clipped(2.5) * s_deg.to_radians();
                wob[axis] = Wobble::new(&mut rng, t_deg.to_radians());
            }
        }
        let cur = draw_segment(&mut rng, 0.0, None);
        let next = draw_segment(&mut rng, cur.end_s, Some(cur.activity));
        let heading_rad = rng.range(-core::f32::consts::PI, core::f32::consts::PI);
        let heading_rate_rad_s = rng.range(-0.25, 0.25);
        Self {
            rng,
            cur,
            next,
            offset_rad,
            wobble,
            gait_phase_rad: 0.0,
            heading_rad,
            heading_rate_rad_s,
            path_xz_m: [0.0, 0.0],
            last_t_s: 0.0,
        }
    }

    /// The pose at `t_s` seconds into the clip. Times must not decrease between calls.
    pub fn sample(&mut self, t_s: f32) -> PoseSample {
        while t_s >= self.cur.end_s {
            self.cur = self.next;
            self.next = draw_segment(&mut self.rng, self.cur.end_s, Some(self.cur.activity));
        }
        let dt_s = (t_s - self.last_t_s).max(0.0);
        self.last_t_s = t_s;

        // Blend weight of the next segment over the last FADE_S of the current one.
        let w_next = smoothstep((t_s - (self.cur.end_s - FADE_S)) / FADE_S);
        let walk_w = walk_weight(&self.cur) * (1.0 - w_next) + walk_weight(&self.next) * w_next;
        let cadence_hz = lerp(cadence(&self.cur), cadence(&self.next), w_next);
        let speed_m_s = walk_w * lerp(speed(&self.cur), speed(&self.next), w_next);
        self.gait_phase_rad = (self.gait_phase_rad + core::f32::consts::TAU * cadence_hz * dt_s)
            % core::f32::consts::TAU;
        self.heading_rad += self.heading_rate_rad_s * walk_w * dt_s;
        self.path_xz_m[0] += speed_m_s * self.heading_rad.sin() * dt_s;
        self.path_xz_m[1] += speed_m_s * self.heading_rad.cos() * dt_s;

        let a = activity_angles(&self.cur, t_s, self.gait_phase_rad);
        let b = activity_angles(&self.next, t_s, self.gait_phase_rad);
        let mut angles = [[0.0f32; 3]; NUM_JOINTS];
        for jn in 0..NUM_JOINTS {
            for axis in 0..3 {
                let v = lerp(a[jn][axis], b[jn][axis], w_next)
                    + self.offset_rad[jn][axis]
                    + self.wobble[jn][axis].at(t_s);
                let lim = LIMITS_DEG[jn];
                angles[jn][axis] =
                    v.clamp(lim[2 * axis].to_radians(), lim[2 * axis + 1].to_radians());
            }
        }
        PoseSample {
            angles,
            heading_rad: self.heading_rad,
            path_xz_m: self.path_xz_m,
            activity: if w_next < 0.5 {
                self.cur.activity
            } else {
                self.next.activity
            },
        }
    }
}

fn draw_segment(rng: &mut Pcg32, start_s: f32, prev: Option<Activity>) -> Segment {
    let mut weights = Activity::WEIGHTS;
    if let Some(p) = prev {
        // Favour a change of activity.
        if let Some(i) = Activity::ALL.iter().position(|a| *a == p) {
            weights[i] *= 0.3;
        }
    }
    let activity = Activity::ALL[rng.weighted(&weights).min(Activity::ALL.len() - 1)];
    let mut s = [0.0f32; 12];
    for v in s.iter_mut() {
        *v = rng.f32();
    }
    let dur_s = rng.range(1.5, 4.0);
    Segment {
        activity,
        start_s,
        end_s: start_s + dur_s,
        s,
        right: rng.chance(0.5),
        both: rng.chance(0.35),
        roll_rad: rng.range(-18.0f32, 18.0).to_radians(),
    }
}

fn walk_weight(seg: &Segment) -> f32 {
    if seg.activity == Activity::Walk {
        1.0
    } else {
        0.0
    }
}

/// Stride frequency (one full gait cycle), Hz.
fn cadence(seg: &Segment) -> f32 {
    0.8 + 0.2 * seg.s[10]
}

/// Walking speed, m/s: cadence times stride length (1.2-1.5 m).
fn speed(seg: &Segment) -> f32 {
    cadence(seg) * (1.2 + 0.3 * seg.s[11])
}

#[inline]
fn lerp(a: f32, b: f32, w: f32) -> f32 {
    a + (b - a) * w
}

#[inline]
fn smoothstep(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// `lo + (hi - lo) * s`, degrees to radians.
#[inline]
fn deg(lo: f32, hi: f32, s: f32) -> f32 {
    (lo + (hi - lo) * s).to_radians()
}

/// Set a left joint and its mirrored right partner from left-side angles.
fn set_pair(a: &mut Angles, left: usize, l: [f32; 3], r: [f32; 3]) {
    a[left] = l;
    a[MIRROR[left]] = [r[0], -r[1], -r[2]];
}

/// Arm angles (left-side convention, radians): `lower` brings the arm down from the
/// T-pose, `fwd` then raises it forward, `elbow` flexes the elbow and `medial` swings the
/// flexed forearm about the upper arm's axis towards the body's midline.
fn arm(lower: f32, fwd: f32, elbow: f32, medial: f32) -> ([f32; 3], [f32; 3]) {
    // Shoulder: Rz lowers the arm (negative for the left arm), then Rx raises it forward
    // (negative). Elbow: Ry flexes (negative for the left arm), then Rx (about the upper
    // arm's axis, which is the elbow frame's x) turns the forearm inwards (positive).
    ([-fwd, 0.0, -lower], [medial, -elbow, 0.0])
}

fn set_arm(a: &mut Angles, right: bool, shoulder: [f32; 3], elbow: [f32; 3]) {
    if right {
        a[j::R_SHOULDER] = [shoulder[0], -shoulder[1], -shoulder[2]];
        a[j::R_ELBOW] = [elbow[0], -elbow[1], -elbow[2]];
    } else {
        a[j::L_SHOULDER] = shoulder;
        a[j::L_ELBOW] = elbow;
    }
}

fn spine(a: &mut Angles, fwd: f32, twist: f32, side: f32) {
    for jn in [j::SPINE1, j::SPINE2, j::SPINE3] {
        a[jn] = [fwd / 3.0, twist / 3.0, side / 3.0];
    }
}

fn head(a: &mut Angles, down: f32, yaw: f32) {
    a[j::NECK] = [down * 0.5, yaw * 0.5, a[j::NECK][2]];
    a[j::HEAD] = [down * 0.5, yaw * 0.5, a[j::HEAD][2]];
}

/// The segment's pose at `t_s` (before noise and limits).
fn activity_angles(seg: &Segment, t_s: f32, gait_rad: f32) -> Angles {
    let mut a = [[0.0f32; 3]; NUM_JOINTS];
    let s = &seg.s;
    let tau = core::f32::consts::TAU;
    // Slow drift within the segment, in [-1, 1].
    let slow =
        |k: usize| (tau * (0.15 + 0.25 * s[k]) * (t_s - seg.start_s) + s[(k + 5) % 12] * tau).sin();
    // Relaxed arms, both sides.
    let (sh, el) = arm(
        deg(68.0, 82.0, s[0]),
        deg(-5.0, 15.0, s[1]),
        deg(5.0, 30.0, s[2]),
        0.0,
    );
    set_arm(&mut a, false, sh, el);
    let (sh, el) = arm(
        deg(68.0, 82.0, s[3]),
        deg(-5.0, 15.0, s[4]),
        deg(5.0, 30.0, s[5]),
        0.0,
    );
    set_arm(&mut a, true, sh, el);
    // Head roll, split over neck and head; then the default gaze (-15 up to 35 down).
    a[j::NECK][2] = 0.4 * seg.roll_rad;
    a[j::HEAD][2] = 0.6 * seg.roll_rad;
    head(&mut a, deg(-15.0, 35.0, s[6]), deg(-20.0, 20.0, s[7]));

    match seg.activity {
        Activity::Stand => {
            a[j::PELVIS] = [
                deg(-3.0, 3.0, s[8]),
                0.0,
                deg(-3.0, 3.0, 0.5 + 0.5 * slow(0)),
            ];
            let knee = deg(0.0, 8.0, s[9]);
            set_pair(
                &mut a,
                j::L_HIP,
                [-knee * 0.5, 0.0, deg(0.0, 6.0, s[10])],
                [-knee * 0.5, 0.0, deg(0.0, 6.0, s[11])],
            );
            set_pair(&mut a, j::L_KNEE, [knee, 0.0, 0.0], [knee, 0.0, 0.0]);
            if s[9] > 0.6 {
                // Holding something in front with one hand.
                let (sh, el) = arm(
                    deg(75.0, 88.0, s[1]),
                    deg(10.0, 30.0, s[2]),
                    deg(60.0, 95.0, s[4]),
                    deg(0.0, 30.0, s[3]),
                );
                set_arm(&mut a, seg.right, sh, el);
                head(&mut a, deg(15.0, 40.0, s[6]), deg(-10.0, 10.0, s[7]));
            }
        }
        Activity::Walk => {
            let leg = |ph: f32, amp_hip: f32, amp_knee: f32| -> ([f32; 3], [f32; 3], [f32; 3]) {
                let hip = deg(3.0, 8.0, s[8]) + amp_hip * ph.sin();
                let swing = (ph + 0.25).cos().max(0.0);
                let knee = deg(4.0, 8.0, s[9])
                    + amp_knee * swing * swing
                    + 0.12 * (ph - 1.9).cos().max(0.0);
                let ankle = 0.15 * ph.cos();
                ([-hip, 0.0, 0.02], [knee, 0.0, 0.0], [ankle, 0.0, 0.0])
            };
            let amp_hip = deg(18.0, 28.0, s[0]);
            let amp_knee = deg(45.0, 62.0, s[1]);
            let (lh, lk, la) = leg(gait_rad, amp_hip, amp_knee);
            let (rh, rk, ra) = leg(gait_rad + core::f32::consts::PI, amp_hip, amp_knee);
            set_pair(&mut a, j::L_HIP, lh, rh);
            set_pair(&mut a, j::L_KNEE, lk, rk);
            set_pair(&mut a, j::L_ANKLE, la, ra);
            let amp_arm = deg(10.0, 30.0, s[2]);
            let lower = deg(72.0, 84.0, s[3]);
            let elbow = deg(12.0, 35.0, s[4]);
            let (lsh, lel) = arm(
                lower,
                -amp_arm * gait_rad.sin(),
                elbow + 0.15 * (-gait_rad.sin()).max(0.0),
                0.0,
            );
            let (rsh, rel) = arm(
                lower,
                amp_arm * gait_rad.sin(),
                elbow + 0.15 * gait_rad.sin().max(0.0),
                0.0,
            );
            set_arm(&mut a, false, lsh, lel);
            set_arm(&mut a, true, rsh, rel);
            a[j::PELVIS] = [deg(0.0, 6.0, s[5]), 0.0, 0.05 * gait_rad.cos()];
            spine(&mut a, deg(0.0, 8.0, s[6]), 0.2 * gait_rad.sin(), 0.0);
            head(&mut a, deg(-5.0, 25.0, s[7]), 0.2 * slow(1));
        }
        Activity::Sit => {
            let hip = deg(80.0, 100.0, s[8]);
            let knee = deg(75.0, 110.0, s[9]);
            let abd = deg(0.0, 15.0, s[10]);
            set_pair(&mut a, j::L_HIP, [-hip, 0.0, abd], [-hip, 0.0, abd]);
            set_pair(
                &mut a,
                j::L_KNEE,
                [knee, 0.0, 0.0],
                [knee + deg(-10.0, 10.0, s[11]), 0.0, 0.0],
            );
            set_pair(
                &mut a,
                j::L_ANKLE,
                [deg(-10.0, 10.0, s[0]), 0.0, 0.0],
                [deg(-10.0, 10.0, s[1]), 0.0, 0.0],
            );
            spine(&mut a, deg(-10.0, 20.0, s[2]), 0.0, 0.0);
            // Hands on the lap, or one arm on a table.
            let (sh, el) = arm(
                deg(75.0, 88.0, s[3]),
                deg(15.0, 40.0, s[4]),
                deg(40.0, 80.0, s[5]),
                deg(10.0, 40.0, s[8]),
            );
            set_arm(&mut a, false, sh, el);
            let (sh, el) = arm(
                deg(75.0, 88.0, s[6]),
                deg(15.0, 40.0, s[7]),
                deg(40.0, 80.0, s[1]),
                deg(10.0, 40.0, s[9]),
            );
            set_arm(&mut a, true, sh, el);
            if seg.both {
                // One arm forward on a table.
                let (sh, el) = arm(
                    deg(70.0, 88.0, s[3]),
                    deg(40.0, 70.0, s[4]),
                    deg(30.0, 70.0, s[5]),
                    deg(0.0, 30.0, s[10]),
                );
                set_arm(&mut a, seg.right, sh, el);
            }
            head(&mut a, deg(10.0, 40.0, s[6]), 0.25 * slow(2));
        }
        Activity::Squat => {
            let hip = deg(95.0, 125.0, s[8]);
            let knee = deg(110.0, 145.0, s[9]);
            let abd = deg(10.0, 25.0, s[10]);
            let dorsi = deg(15.0, 30.0, s[11]);
            set_pair(&mut a, j::L_HIP, [-hip, 0.0, abd], [-hip, 0.0, abd]);
            set_pair(&mut a, j::L_KNEE, [knee, 0.0, 0.0], [knee, 0.0, 0.0]);
            set_pair(&mut a, j::L_ANKLE, [-dorsi, 0.0, 0.0], [-dorsi, 0.0, 0.0]);
            a[j::PELVIS] = [deg(0.0, 15.0, s[0]), 0.0, 0.0];
            spine(&mut a, deg(15.0, 35.0, s[1]), 0.0, 0.0);
            let (sh, el) = arm(
                deg(75.0, 90.0, s[2]),
                deg(30.0, 70.0, s[3]),
                deg(20.0, 60.0, s[4]),
                deg(0.0, 30.0, s[5]),
            );
            set_arm(&mut a, false, sh, el);
            let (sh, el) = arm(
                deg(75.0, 90.0, s[5]),
                deg(30.0, 70.0, s[6]),
                deg(20.0, 60.0, s[7]),
                deg(0.0, 30.0, s[2]),
            );
            set_arm(&mut a, true, sh, el);
            head(&mut a, deg(5.0, 35.0, s[1]), 0.2 * slow(3));
        }
        Activity::BendForward => {
            let lean = deg(30.0, 60.0, s[8]);
            let bend = deg(15.0, 40.0, s[9]);
            let knee = deg(0.0, 20.0, s[10]);
            a[j::PELVIS] = [lean, 0.0, 0.0];
            set_pair(
                &mut a,
                j::L_HIP,
                [-lean - knee * 0.5, 0.0, 0.03],
                [-lean - knee * 0.5, 0.0, 0.03],
            );
            set_pair(&mut a, j::L_KNEE, [knee, 0.0, 0.0], [knee, 0.0, 0.0]);
            set_pair(
                &mut a,
                j::L_ANKLE,
                [-knee * 0.5, 0.0, 0.0],
                [-knee * 0.5, 0.0, 0.0],
            );
            spine(&mut a, bend, 0.0, 0.0);
            // Arms hang towards the floor, or reach down to it.
            let hang = lean + bend + deg(-10.0, 30.0, s[11]);
            let (sh, el) = arm(deg(70.0, 85.0, s[0]), hang, deg(5.0, 30.0, s[1]), 0.0);
            set_arm(&mut a, false, sh, el);
            let (sh, el) = arm(
                deg(70.0, 85.0, s[2]),
                hang + deg(-10.0, 10.0, s[3]),
                deg(5.0, 30.0, s[4]),
                0.0,
            );
            set_arm(&mut a, true, sh, el);
            head(&mut a, deg(-30.0, 5.0, s[5]), 0.2 * slow(4));
        }
        Activity::Reach => {
            let fwd = deg(45.0, 120.0, s[8]) + 0.2 * slow(0);
            // Mostly straight ahead (lowered 70-92); sometimes out to the side (35-70).
            let lower = if s[9] < 0.7 {
                deg(70.0, 92.0, s[9] / 0.7)
            } else {
                deg(35.0, 70.0, (s[9] - 0.7) / 0.3)
            } + 0.1 * slow(1);
            let elbow = deg(0.0, 35.0, s[10]);
            let (sh, el) = arm(lower, fwd, elbow, deg(-10.0, 20.0, s[11]));
            set_arm(&mut a, seg.right, sh, el);
            if seg.both {
                let (sh, el) = arm(
                    lower + deg(-10.0, 10.0, s[0]),
                    fwd + deg(-15.0, 15.0, s[1]),
                    elbow,
                    0.0,
                );
                set_arm(&mut a, !seg.right, sh, el);
            }
            let side = if seg.right { -1.0 } else { 1.0 };
            spine(
                &mut a,
                deg(-5.0, 20.0, s[2]),
                side * deg(0.0, 20.0, s[3]),
                0.0,
            );
            head(&mut a, deg(-5.0, 30.0, s[4]), side * deg(0.0, 30.0, s[5]));
        }
        Activity::ArmsCrossed => {
            let lower = deg(72.0, 85.0, s[8]);
            let fwd = deg(15.0, 35.0, s[9]);
            let elbow = deg(95.0, 120.0, s[10]);
            let medial = deg(55.0, 80.0, s[11]);
            let (sh, el) = arm(lower, fwd, elbow, medial);
            set_arm(&mut a, false, sh, el);
            let (sh, el) = arm(lower, fwd + 0.08, elbow, medial);
            set_arm(&mut a, true, sh, el);
            head(&mut a, deg(0.0, 30.0, s[0]), 0.3 * slow(2));
        }
        Activity::HandsToFace => {
            let lower = deg(70.0, 88.0, s[8]);
            let fwd = deg(40.0, 70.0, s[9]);
            let elbow = deg(115.0, 145.0, s[10]);
            let (sh, el) = arm(lower, fwd, elbow, deg(10.0, 35.0, s[11]));
            set_arm(&mut a, seg.right, sh, el);
            if seg.both {
                let (sh, el) = arm(
                    lower,
                    fwd + deg(-10.0, 10.0, s[0]),
                    elbow,
                    deg(10.0, 35.0, s[2]),
                );
                set_arm(&mut a, !seg.right, sh, el);
            }
            head(&mut a, deg(0.0, 25.0, s[1]), 0.15 * slow(3));
        }
        Activity::LookAtHands => {
            // Both hands in front of the belly or chest, the head well down.
            let lower = deg(72.0, 88.0, s[8]);
            let fwd = deg(25.0, 60.0, s[9]);
            let elbow = deg(65.0, 110.0, s[10]);
            let (sh, el) = arm(lower, fwd, elbow, deg(15.0, 45.0, s[11]));
            set_arm(&mut a, false, sh, el);
            let (sh, el) = arm(
                lower + deg(-6.0, 6.0, s[0]),
                fwd + deg(-10.0, 10.0, s[1]),
                elbow + deg(-15.0, 15.0, s[2]),
                deg(15.0, 45.0, s[3]),
            );
            set_arm(&mut a, true, sh, el);
            spine(&mut a, deg(0.0, 15.0, s[4]), 0.0, 0.0);
            head(&mut a, deg(45.0, 85.0, s[5]) + 0.08 * slow(1), 0.15 * slow(2));
        }
        Activity::HandNearLens => {
            // The hand comes up in front of the face, about 15-40 cm below the lens.
            let lower = deg(65.0, 95.0, s[8]) + 0.05 * slow(0);
            let fwd = deg(80.0, 120.0, s[9]) + 0.08 * slow(1);
            let elbow = deg(45.0, 110.0, s[10]) + 0.1 * slow(3);
            let (sh, el) = arm(lower, fwd, elbow, deg(0.0, 40.0, s[11]));
            set_arm(&mut a, seg.right, sh, el);
            head(&mut a, deg(0.0, 40.0, s[4]), 0.15 * slow(2));
        }
        Activity::LookUp => {
            a[j::PELVIS] = [deg(-8.0, 0.0, s[8]), 0.0, 0.0];
            spine(&mut a, deg(-20.0, -5.0, s[9]), 0.0, 0.0);
            head(&mut a, deg(-60.0, -25.0, s[10]), 0.4 * slow(4));
            if s[11] > 0.5 {
                // Hands on the hips.
                let (sh, el) = arm(
                    deg(55.0, 70.0, s[0]),
                    deg(-25.0, -5.0, s[1]),
                    deg(70.0, 100.0, s[2]),
                    deg(30.0, 60.0, s[6]),
                );
                set_arm(&mut a, false, sh, el);
                let (sh, el) = arm(
                    deg(55.0, 70.0, s[3]),
                    deg(-25.0, -5.0, s[4]),
                    deg(70.0, 100.0, s[5]),
                    deg(30.0, 60.0, s[7]),
                );
                set_arm(&mut a, true, sh, el);
            }
        }
    }
    a
}

/// `Rx(x) Ry(y) Rz(z)`.
pub fn euler_to_mat3(e: [f32; 3]) -> Mat3 {
    Mat3::from_rotation_x(e[0]) * Mat3::from_rotation_y(e[1]) * Mat3::from_rotation_z(e[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_stay_within_limits_and_are_smooth() {
        let mut clip = Clip::new(Pcg32::new(3));
        let mut prev: Option<Angles> = None;
        let mut seen = [false; Activity::ALL.len()];
        for f in 0..30 * 240 {
            let p = clip.sample(f as f32 / 30.0);
            seen[Activity::ALL.iter().position(|a| *a == p.activity).unwrap()] = true;
            for jn in 0..NUM_JOINTS {
                for axis in 0..3 {
                    let v = p.angles[jn][axis].to_degrees();
                    let lim = LIMITS_DEG[jn];
                    assert!(
                        v >= lim[2 * axis] - 1e-3 && v <= lim[2 * axis + 1] + 1e-3,
                        "joint {jn} axis {axis}: {v}"
                    );
                    if let Some(q) = prev {
                        // 30 fps: no joint moves faster than 540 deg/s (18 deg per frame; a
                        // knee in the swing phase of a brisk walk reaches about 400 deg/s).
                        let d = (p.angles[jn][axis] - q[jn][axis]).abs().to_degrees();
                        assert!(d < 18.0, "frame {f} joint {jn} axis {axis} jumped {d} deg");
                    }
                }
            }
            prev = Some(p.angles);
        }
        assert!(
            seen.iter().all(|s| *s),
            "every activity appears in 4 minutes: {seen:?}"
        );
    }

    #[test]
    fn mirrored_limits_are_consistent() {
        for jn in 0..NUM_JOINTS {
            let m = MIRROR[jn];
            let (a, b) = (LIMITS_DEG[jn], LIMITS_DEG[m]);
            assert_eq!(a[0], b[0]);
            assert_eq!(a[1], b[1]);
            assert_eq!(a[2], -b[3]);
            assert_eq!(a[4], -b[5]);
        }
    }

    #[test]
    fn axis_angle_round_trip() {
        for e in [
            [0.3f32, -0.2, 0.9],
            [-1.4, 0.1, 0.05],
            [0.0, 0.0, 0.0],
            [2.0, 0.4, -0.3],
        ] {
            let m = euler_to_mat3(e);
            let aa = f2m_runtime::smpl::rotation::mat3_to_axis_angle(m).unwrap();
            let back = if aa.length() > 0.0 {
                Mat3::from_axis_angle(aa.normalize(), aa.length())
            } else {
                Mat3::IDENTITY
            };
            assert!(back.abs_diff_eq(m, 1e-5), "{e:?}");
        }
    }
}
