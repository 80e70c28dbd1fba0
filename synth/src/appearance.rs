//! Subjects: body shape, mount and clothing, derived from (split, subject index) only.
//!
//! Identity: `identity_seed = mix64(split_code << 56 | index)` where `mix64` is a
//! bijection, so different (split, index) pairs always give different identity streams
//! and the train / val / test populations never share a subject, whatever `--seed` is.
//! The seed of a run only changes motion, scene, light and noise.
//!
//! Each vertex gets a region from its dominant skinning joint and its shaped rest
//! position (shirt above the subject's waist line, trousers below it, sleeves and legs
//! long or short, shoes, skin, hair); each region has a base colour and a procedural
//! pattern evaluated once per subject at the rest position: solid, stripes, checks or
//! noise. Ranges are in `docs/synth.md`.

use glam::Vec3;

use super::mount::{MountParams, MOUNT_RANGES};
use super::pose::j;
use super::rng::{derive, mix64, Pcg32};
use super::style::Style;

/// Number of shape parameters drawn.
pub const NUM_BETAS: usize = 10;
/// Betas are N(0, 1) clipped to this magnitude.
pub const BETA_CLIP: f32 = 2.0;

/// The dataset split a subject belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub fn code(self) -> u64 {
        match self {
            Split::Train => 0,
            Split::Val => 1,
            Split::Test => 2,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// A procedural pattern (evaluated at the rest-pose vertex, so it moves with the body).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Solid,
    /// Horizontal stripes (along the body's height), period in metres.
    Stripes {
        period_m: f32,
        duty: f32,
    },
    /// Vertical stripes (across the body, along x), period in metres.
    VStripes {
        period_m: f32,
        duty: f32,
    },
    /// A 3D checker, cell size in metres.
    Checks {
        cell_m: f32,
    },
    /// Value noise, feature size in metres.
    Noise {
        scale_m: f32,
    },
    /// A smooth blend from the first colour to the second along the height.
    Gradient {
        length_m: f32,
    },
    // Held-out families (`Style::Heldout` only).
    /// Polka dots on a 3D lattice: spacing and dot radius, metres.
    Dots {
        spacing_m: f32,
        radius_m: f32,
    },
    /// Camouflage: thresholded two-octave noise, two levels (base, second, and a dark
    /// third shade of the second).
    Camo {
        scale_m: f32,
    },
    /// Stripes at 45 degrees (along x + y).
    Diagonal {
        period_m: f32,
        duty: f32,
    },
}

impl Pattern {
    /// Whether the pattern belongs to the held-out family.
    #[allow(dead_code)] // tests
    pub fn is_heldout(&self) -> bool {
        matches!(
            self,
            Pattern::Dots { .. } | Pattern::Camo { .. } | Pattern::Diagonal { .. }
        )
    }
}

/// A material: two colours and how they are mixed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    pub base: [f32; 3],
    pub second: [f32; 3],
    pub pattern: Pattern,
}

/// Where a vertex is on the body, for its material.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    Skin,
    Hair,
    Shirt,
    /// The part of the arms the shirt covers (its own material in 20% of subjects).
    Sleeve,
    Trousers,
    Shoes,
    Gloves,
    Socks,
}

/// One synthetic person.
#[derive(Clone, Debug, PartialEq)]
pub struct Subject {
    pub split: Split,
    pub index: u32,
    /// Recorded `subject_id`: `split_code * 1_000_000 + index`.
    pub id: u32,
    pub identity_seed: u64,
    pub betas: [f32; NUM_BETAS],
    pub mount: MountParams,
    pub skin: Material,
    pub hair: Material,
    pub shirt: Material,
    pub sleeves: Material,
    pub trousers: Material,
    /// `None`: bare feet or socks.
    pub shoes: Option<Material>,
    /// Socks on bare feet (only without shoes).
    pub socks: Option<Material>,
    pub gloves: Option<Material>,
    /// Where the sleeves end along the arm: 0 at the shoulder joint, 1 at the wrist
    /// joint (negative: sleeveless, the shoulder bare too).
    pub sleeve_frac: f32,
    /// Where the trousers end along the leg: 0 at the hip joint, 1 at the ankle joint.
    pub trouser_frac: f32,
    /// Waist line between the pelvis (0) and spine1 (1) joint heights.
    pub waist_frac: f32,
}

/// Skin tones (sRGB 0-255), from light to dark; a subject jitters one of them.
const SKIN_TONES: [[f32; 3]; 6] = [
    [236.0, 200.0, 180.0],
    [224.0, 172.0, 140.0],
    [198.0, 144.0, 106.0],
    [160.0, 110.0, 78.0],
    [118.0, 80.0, 56.0],
    [84.0, 56.0, 42.0],
];

const HAIR: [[f32; 3]; 5] = [
    [30.0, 24.0, 20.0],
    [70.0, 48.0, 30.0],
    [140.0, 100.0, 60.0],
    [200.0, 170.0, 110.0],
    [120.0, 120.0, 120.0],
];

fn jitter(rng: &mut Pcg32, c: [f32; 3], amount: f32) -> [f32; 3] {
    let g = 1.0 + rng.range(-amount, amount);
    [
        (c[0] * g * (1.0 + rng.range(-0.04, 0.04))).clamp(0.0, 255.0),
        (c[1] * g * (1.0 + rng.range(-0.04, 0.04))).clamp(0.0, 255.0),
        (c[2] * g * (1.0 + rng.range(-0.04, 0.04))).clamp(0.0, 255.0),
    ]
}

/// A random clothing colour: hue anywhere, saturation and value spread so that greys,
/// darks and pastels all occur.
pub fn cloth_colour(rng: &mut Pcg32) -> [f32; 3] {
    let h = rng.f32() * 6.0;
    let s = if rng.chance(0.25) {
        rng.range(0.0, 0.12)
    } else {
        rng.range(0.2, 0.9)
    };
    let v = rng.range(0.12, 0.95);
    hsv(h, s, v)
}

/// HSV (`h` in `[0, 6)`) to sRGB 0-255.
pub fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [(r + m) * 255.0, (g + m) * 255.0, (b + m) * 255.0]
}

fn draw_pattern(rng: &mut Pcg32, style: Style) -> Pattern {
    match style {
        Style::Train => match rng.weighted(&[0.32, 0.16, 0.1, 0.14, 0.18, 0.1]) {
            0 => Pattern::Solid,
            1 => Pattern::Stripes {
                period_m: rng.range(0.02, 0.16),
                duty: rng.range(0.3, 0.7),
            },
            2 => Pattern::VStripes {
                period_m: rng.range(0.02, 0.12),
                duty: rng.range(0.3, 0.7),
            },
            3 => Pattern::Checks {
                cell_m: rng.range(0.02, 0.1),
            },
            4 => Pattern::Noise {
                scale_m: rng.range(0.015, 0.1),
            },
            _ => Pattern::Gradient {
                length_m: rng.range(0.3, 1.2),
            },
        },
        Style::Heldout => match rng.weighted(&[0.4, 0.35, 0.25]) {
            0 => {
                let spacing_m = rng.range(0.03, 0.1);
                Pattern::Dots {
                    spacing_m,
                    radius_m: spacing_m * rng.range(0.18, 0.38),
                }
            }
            1 => Pattern::Camo {
                scale_m: rng.range(0.04, 0.12),
            },
            _ => Pattern::Diagonal {
                period_m: rng.range(0.03, 0.14),
                duty: rng.range(0.3, 0.7),
            },
        },
    }
}

fn draw_material(rng: &mut Pcg32, style: Style) -> Material {
    let base = cloth_colour(rng);
    let second = if rng.chance(0.5) {
        cloth_colour(rng)
    } else {
        // A shade of the base.
        let k = rng.range(0.4, 0.8);
        [base[0] * k, base[1] * k, base[2] * k]
    };
    Material {
        base,
        second,
        pattern: draw_pattern(rng, style),
    }
}

/// Sleeve end along the arm (0 shoulder, 1 wrist): long, short, three-quarter,
/// sleeveless or anywhere.
fn draw_sleeve_frac(rng: &mut Pcg32) -> f32 {
    match rng.weighted(&[0.35, 0.25, 0.15, 0.1, 0.15]) {
        0 => rng.range(0.92, 1.0),
        1 => rng.range(0.15, 0.45),
        2 => rng.range(0.5, 0.9),
        3 => rng.range(-0.15, 0.0),
        _ => rng.range(-0.1, 1.0),
    }
}

/// Trouser end along the leg (0 hip, 1 ankle): full length, shorts, cropped or anywhere.
fn draw_trouser_frac(rng: &mut Pcg32) -> f32 {
    match rng.weighted(&[0.55, 0.2, 0.1, 0.15]) {
        0 => rng.range(0.97, 1.0),
        1 => rng.range(0.25, 0.55),
        2 => rng.range(0.6, 0.9),
        _ => rng.range(0.15, 1.0),
    }
}

impl Subject {
    /// The identity seed of `(split, index)`: distinct for distinct pairs.
    pub const fn identity_seed(split_code: u64, index: u32) -> u64 {
        mix64((split_code << 56) | index as u64)
    }

    /// The subject `index` of `split`, dressed from `style`'s clothing-pattern family
    /// (shape, mount, skin and hair do not depend on the style).
    pub fn new(split: Split, index: u32, style: Style) -> Self {
        let identity_seed = Self::identity_seed(split.code(), index);
        let mut rng = Pcg32::new(derive(identity_seed, 1, 0));
        let mut betas = [0.0f32; NUM_BETAS];
        for b in betas.iter_mut() {
            *b = rng.normal_clipped(BETA_CLIP);
        }
        let mut mrng = Pcg32::new(derive(identity_seed, 2, 0));
        let mount = MountParams::draw(&mut mrng, &MOUNT_RANGES);
        let mut arng = Pcg32::new(derive(identity_seed, 3, 0));
        let tone = SKIN_TONES[arng.below(SKIN_TONES.len() as u32) as usize];
        let skin_c = jitter(&mut arng, tone, 0.08);
        let skin = Material {
            base: skin_c,
            second: [skin_c[0] * 0.92, skin_c[1] * 0.9, skin_c[2] * 0.9],
            pattern: Pattern::Noise { scale_m: 0.05 },
        };
        let hair_base = HAIR[arng.below(HAIR.len() as u32) as usize];
        let hair_c = jitter(&mut arng, hair_base, 0.15);
        let hair = Material {
            base: hair_c,
            second: [hair_c[0] * 0.7, hair_c[1] * 0.7, hair_c[2] * 0.7],
            pattern: Pattern::Noise { scale_m: 0.01 },
        };
        // Clothing: its own stream per style, so that the two styles dress the same
        // person in unrelated clothes.
        let mut crng = Pcg32::new(derive(identity_seed, 4, style.code()));
        let shirt = draw_material(&mut crng, style);
        let sleeves = if crng.chance(0.2) {
            draw_material(&mut crng, style)
        } else {
            shirt
        };
        let mut trousers = draw_material(&mut crng, style);
        if crng.chance(0.35) {
            // Jeans, greys and blacks are common (plain or with the style's pattern).
            trousers.base = [
                [60.0, 80.0, 120.0],
                [40.0, 40.0, 45.0],
                [110.0, 110.0, 105.0],
                [150.0, 130.0, 100.0],
            ][crng.below(4) as usize];
            trousers.base = jitter(&mut crng, trousers.base, 0.15);
            trousers.second = [
                trousers.base[0] * 0.8,
                trousers.base[1] * 0.8,
                trousers.base[2] * 0.8,
            ];
            if style == Style::Train {
                trousers.pattern = Pattern::Noise { scale_m: 0.02 };
            }
        }
        let shoes = crng.chance(0.85).then(|| {
            let base = if crng.chance(0.5) {
                jitter(&mut crng, [35.0, 32.0, 30.0], 0.3)
            } else {
                cloth_colour(&mut crng)
            };
            Material {
                base,
                second: [230.0, 230.0, 225.0],
                pattern: Pattern::Solid,
            }
        });
        let socks = (shoes.is_none() && crng.chance(0.5)).then(|| draw_material(&mut crng, style));
        let gloves = crng.chance(0.12).then(|| {
            let mut m = draw_material(&mut crng, style);
            if crng.chance(0.5) {
                m.pattern = Pattern::Solid;
            }
            m
        });
        let sleeve_frac = draw_sleeve_frac(&mut crng);
        let trouser_frac = draw_trouser_frac(&mut crng);
        let waist_frac = crng.range(0.2, 1.1);
        Self {
            split,
            index,
            id: (split.code() as u32) * 1_000_000 + index,
            identity_seed,
            betas,
            mount,
            skin,
            hair,
            shirt,
            sleeves,
            trousers,
            shoes,
            socks,
            gloves,
            sleeve_frac,
            trouser_frac,
            waist_frac,
        }
    }

    /// The region of a vertex with dominant joint `joint` at shaped rest position `p`,
    /// given the shaped rest joints (the rest pose is a T-pose: arms along x, legs
    /// along -y).
    pub fn region(&self, joint: usize, p: Vec3, joints_rest: &[Vec3; 24]) -> Region {
        let waist_y = joints_rest[j::PELVIS].y
            + self.waist_frac * (joints_rest[j::SPINE1].y - joints_rest[j::PELVIS].y);
        // Position along the arm (0 shoulder joint, 1 wrist joint) and leg (0 hip, 1 ankle).
        let arm_s = |left: bool| {
            let (sh, wr) = if left {
                (joints_rest[j::L_SHOULDER], joints_rest[j::L_WRIST])
            } else {
                (joints_rest[j::R_SHOULDER], joints_rest[j::R_WRIST])
            };
            (p.x - sh.x) / (wr.x - sh.x)
        };
        let leg_s = |left: bool| {
            let (hip, ank) = if left {
                (joints_rest[j::L_HIP], joints_rest[j::L_ANKLE])
            } else {
                (joints_rest[j::R_HIP], joints_rest[j::R_ANKLE])
            };
            (hip.y - p.y) / (hip.y - ank.y)
        };
        match joint {
            j::HEAD => {
                let h = joints_rest[j::HEAD];
                if p.y > h.y + 0.11 || (p.z < h.z - 0.03 && p.y > h.y - 0.01) {
                    Region::Hair
                } else {
                    Region::Skin
                }
            }
            j::NECK => Region::Skin,
            j::PELVIS | j::SPINE1 | j::SPINE2 | j::SPINE3 => {
                if p.y > waist_y {
                    Region::Shirt
                } else {
                    Region::Trousers
                }
            }
            j::L_COLLAR | j::R_COLLAR => Region::Shirt,
            j::L_SHOULDER | j::R_SHOULDER | j::L_ELBOW | j::R_ELBOW | j::L_WRIST
            | j::R_WRIST | j::L_HAND | j::R_HAND => {
                let left = matches!(joint, j::L_SHOULDER | j::L_ELBOW | j::L_WRIST | j::L_HAND);
                let s = arm_s(left);
                // The shoulder joint's vertices nearest the torso stay under the shirt.
                let shoulder = matches!(joint, j::L_SHOULDER | j::R_SHOULDER);
                if s < self.sleeve_frac || (shoulder && s < -0.15) {
                    Region::Sleeve
                } else if s > 1.03 && self.gloves.is_some() {
                    Region::Gloves
                } else {
                    Region::Skin
                }
            }
            j::L_HIP | j::R_HIP | j::L_KNEE | j::R_KNEE | j::L_ANKLE | j::R_ANKLE
            | j::L_FOOT | j::R_FOOT => {
                let left = matches!(joint, j::L_HIP | j::L_KNEE | j::L_ANKLE | j::L_FOOT);
                let ankle = joints_rest[if left { j::L_ANKLE } else { j::R_ANKLE }];
                let foot = matches!(joint, j::L_FOOT | j::R_FOOT) || p.y < ankle.y + 0.03;
                if foot && self.shoes.is_some() {
                    Region::Shoes
                } else if p.y < ankle.y + 0.06 && self.socks.is_some() {
                    Region::Socks
                } else if leg_s(left) < self.trouser_frac || (matches!(joint, j::L_HIP | j::R_HIP) && leg_s(left) < 0.1)
                {
                    Region::Trousers
                } else {
                    Region::Skin
                }
            }
            _ => Region::Skin,
        }
    }

    pub fn material(&self, r: Region) -> &Material {
        match r {
            Region::Skin => &self.skin,
            Region::Hair => &self.hair,
            Region::Shirt => &self.shirt,
            Region::Sleeve => &self.sleeves,
            Region::Trousers => &self.trousers,
            Region::Shoes => self.shoes.as_ref().unwrap_or(&self.skin),
            Region::Gloves => self.gloves.as_ref().unwrap_or(&self.skin),
            Region::Socks => self.socks.as_ref().unwrap_or(&self.skin),
        }
    }
}

/// A 32-bit integer hash of a lattice point (multiply-xorshift; cheap enough per pixel).
#[inline]
pub fn hash32(x: i32, y: i32, z: i32, salt: u32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ (z as u32).wrapping_mul(0xCB1A_B31F)
        ^ salt.wrapping_mul(0x9E37_79B9);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297A_2D39);
    h ^ (h >> 15)
}

/// A hash of a lattice point to `[0, 1)`.
#[inline]
pub fn lattice(x: i32, y: i32, z: i32, salt: u32) -> f32 {
    (hash32(x, y, z, salt) >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// `floor` without a libm call (x86-64's baseline has no rounding instruction), for
/// `|x| < 2^31`; also the integer.
#[inline]
pub fn floor_i(x: f32) -> (f32, i32) {
    let i = x as i32;
    let i = if (i as f32) > x { i - 1 } else { i };
    (i as f32, i)
}

/// Trilinear value noise in `[0, 1)`.
pub fn value_noise3(p: Vec3, salt: u32) -> f32 {
    let ((fx, x), (fy, y), (fz, z)) = (floor_i(p.x), floor_i(p.y), floor_i(p.z));
    let f = Vec3::new(fx, fy, fz);
    let t = p - f;
    let s = t * t * (Vec3::splat(3.0) - 2.0 * t);
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = (if dx == 1 { s.x } else { 1.0 - s.x })
                    * (if dy == 1 { s.y } else { 1.0 - s.y })
                    * (if dz == 1 { s.z } else { 1.0 - s.z });
                acc += w * lattice(x + dx, y + dy, z + dz, salt);
            }
        }
    }
    acc
}

/// The albedo (sRGB 0-255) of `m` at rest position `p`.
pub fn albedo(m: &Material, p: Vec3, salt: u32) -> [f32; 3] {
    let stripe = |q: f32, duty: f32| {
        let ph = q - floor_i(q).0;
        if ph < duty {
            1.0
        } else {
            0.0
        }
    };
    let mut third = false;
    let w = match m.pattern {
        Pattern::Solid => 0.0,
        Pattern::Stripes { period_m, duty } => stripe(p.y / period_m, duty),
        Pattern::VStripes { period_m, duty } => stripe(p.x / period_m, duty),
        Pattern::Diagonal { period_m, duty } => {
            stripe((p.x + p.y) * core::f32::consts::FRAC_1_SQRT_2 / period_m, duty)
        }
        Pattern::Checks { cell_m } => {
            let c = p / cell_m;
            ((floor_i(c.x).1 + floor_i(c.y).1 + floor_i(c.z).1) & 1) as f32
        }
        Pattern::Noise { scale_m } => {
            let n = 0.65 * value_noise3(p / scale_m, salt)
                + 0.35 * value_noise3(p / (0.37 * scale_m), salt ^ 1);
            smooth01((n - 0.3) / 0.4)
        }
        Pattern::Gradient { length_m } => {
            let q = p.y / length_m;
            smooth01(1.0 - (2.0 * (q - floor_i(q).0) - 1.0).abs())
        }
        Pattern::Dots {
            spacing_m,
            radius_m,
        } => {
            let c = p / spacing_m;
            let centre = Vec3::new(floor_i(c.x).0 + 0.5, floor_i(c.y).0 + 0.5, floor_i(c.z).0 + 0.5);
            let d = (c - centre).length() * spacing_m;
            if d < radius_m {
                1.0
            } else {
                0.0
            }
        }
        Pattern::Camo { scale_m } => {
            let n = 0.6 * value_noise3(p / scale_m, salt) + 0.4 * value_noise3(p / (0.45 * scale_m), salt ^ 3);
            if n > 0.62 {
                third = true;
                1.0
            } else if n > 0.45 {
                1.0
            } else {
                0.0
            }
        }
    };
    let second = if third {
        [m.second[0] * 0.5, m.second[1] * 0.5, m.second[2] * 0.45]
    } else {
        m.second
    };
    // Fine fabric grain on top.
    let grain = 0.94 + 0.12 * value_noise3(p / 0.006, salt ^ 7);
    let mut out = [0.0f32; 3];
    for c in 0..3 {
        out[c] = ((m.base[c] + (second[c] - m.base[c]) * w) * grain).clamp(0.0, 255.0);
    }
    out
}

#[inline]
fn smooth01(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_never_share_identities() {
        let mut seeds = Vec::new();
        for split in [Split::Train, Split::Val, Split::Test] {
            for i in 0..2000 {
                seeds.push(Subject::identity_seed(split.code(), i));
            }
        }
        let n = seeds.len();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), n);
        let a = Subject::new(Split::Train, 5, Style::Train);
        assert_eq!(a, Subject::new(Split::Train, 5, Style::Train));
        assert_ne!(a.betas, Subject::new(Split::Val, 5, Style::Train).betas);
        // The style dresses the person; it does not change who they are.
        let h = Subject::new(Split::Train, 5, Style::Heldout);
        assert_eq!((a.betas, a.mount, a.skin), (h.betas, h.mount, h.skin));
        assert!(a.betas.iter().all(|b| b.abs() <= BETA_CLIP));
    }

    #[test]
    fn clothing_patterns_of_the_two_styles_are_disjoint() {
        let (mut sleeves, mut trousers) = (Vec::new(), Vec::new());
        for i in 0..400 {
            let t = Subject::new(Split::Train, i, Style::Train);
            let h = Subject::new(Split::Test, i, Style::Heldout);
            for m in [&t.shirt, &t.sleeves, &t.trousers].into_iter().chain(t.socks.iter()).chain(t.gloves.iter()) {
                assert!(!m.pattern.is_heldout(), "train subject {i}: {:?}", m.pattern);
            }
            for m in [&h.shirt, &h.sleeves, &h.trousers].into_iter().chain(h.socks.iter()).chain(h.gloves.iter()) {
                assert!(m.pattern.is_heldout() || m.pattern == Pattern::Solid, "held-out subject {i}: {:?}", m.pattern);
            }
            assert!(h.shirt.pattern.is_heldout(), "{:?}", h.shirt.pattern);
            sleeves.push(t.sleeve_frac);
            trousers.push(t.trouser_frac);
        }
        // Continuous lengths: sleeveless to long, shorts to full length, many values.
        let lo = |v: &[f32]| v.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = |v: &[f32]| v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        assert!(lo(&sleeves) < 0.0 && hi(&sleeves) > 0.95);
        assert!(lo(&trousers) < 0.3 && hi(&trousers) > 0.97);
        let mut distinct = sleeves.clone();
        distinct.sort_by(f32::total_cmp);
        distinct.dedup();
        assert!(distinct.len() > 390);
    }
}
