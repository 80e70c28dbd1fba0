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

use super::mount::{Mount, MOUNT_RANGES};
use super::pose::j;
use super::rng::{derive, mix64, Pcg32};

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

/// A procedural pattern.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Solid,
    /// Horizontal stripes (along the body's height), period in metres.
    Stripes {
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
    Trousers,
    Shoes,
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
    pub mount: Mount,
    pub skin: Material,
    pub hair: Material,
    pub shirt: Material,
    pub trousers: Material,
    pub shoes: Material,
    pub long_sleeves: bool,
    pub long_trousers: bool,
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

fn draw_pattern(rng: &mut Pcg32) -> Pattern {
    match rng.weighted(&[0.4, 0.25, 0.15, 0.2]) {
        0 => Pattern::Solid,
        1 => Pattern::Stripes {
            period_m: rng.range(0.04, 0.14),
            duty: rng.range(0.3, 0.7),
        },
        2 => Pattern::Checks {
            cell_m: rng.range(0.03, 0.09),
        },
        _ => Pattern::Noise {
            scale_m: rng.range(0.02, 0.08),
        },
    }
}

fn draw_material(rng: &mut Pcg32) -> Material {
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
        pattern: draw_pattern(rng),
    }
}

impl Subject {
    /// The identity seed of `(split, index)`: distinct for distinct pairs.
    pub const fn identity_seed(split_code: u64, index: u32) -> u64 {
        mix64((split_code << 56) | index as u64)
    }

    /// The subject `index` of `split`.
    pub fn new(split: Split, index: u32) -> Self {
        let identity_seed = Self::identity_seed(split.code(), index);
        let mut rng = Pcg32::new(derive(identity_seed, 1, 0));
        let mut betas = [0.0f32; NUM_BETAS];
        for b in betas.iter_mut() {
            *b = rng.normal_clipped(BETA_CLIP);
        }
        let mut mrng = Pcg32::new(derive(identity_seed, 2, 0));
        let mount = Mount::draw(&mut mrng, &MOUNT_RANGES);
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
        let shirt = draw_material(&mut arng);
        let mut trousers = draw_material(&mut arng);
        if arng.chance(0.4) {
            // Jeans, greys and blacks are common.
            trousers.base = [
                [60.0, 80.0, 120.0],
                [40.0, 40.0, 45.0],
                [110.0, 110.0, 105.0],
                [150.0, 130.0, 100.0],
            ][arng.below(4) as usize];
            trousers.base = jitter(&mut arng, trousers.base, 0.15);
            trousers.second = [
                trousers.base[0] * 0.8,
                trousers.base[1] * 0.8,
                trousers.base[2] * 0.8,
            ];
            trousers.pattern = Pattern::Noise { scale_m: 0.02 };
        }
        let shoe_c = if arng.chance(0.5) {
            jitter(&mut arng, [35.0, 32.0, 30.0], 0.3)
        } else {
            cloth_colour(&mut arng)
        };
        let shoes = Material {
            base: shoe_c,
            second: [230.0, 230.0, 225.0],
            pattern: Pattern::Solid,
        };
        let long_sleeves = arng.chance(0.5);
        let long_trousers = arng.chance(0.75);
        let waist_frac = arng.range(0.2, 1.1);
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
            trousers,
            shoes,
            long_sleeves,
            long_trousers,
            waist_frac,
        }
    }

    /// The region of a vertex with dominant joint `joint` at shaped rest position `p`,
    /// given the shaped rest joints.
    pub fn region(&self, joint: usize, p: Vec3, joints_rest: &[Vec3; 24]) -> Region {
        let waist_y = joints_rest[j::PELVIS].y
            + self.waist_frac * (joints_rest[j::SPINE1].y - joints_rest[j::PELVIS].y);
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
            j::L_COLLAR | j::R_COLLAR | j::L_SHOULDER | j::R_SHOULDER => Region::Shirt,
            j::L_ELBOW | j::R_ELBOW => {
                if self.long_sleeves {
                    Region::Shirt
                } else {
                    Region::Skin
                }
            }
            j::L_HIP | j::R_HIP => Region::Trousers,
            j::L_KNEE | j::R_KNEE => {
                if self.long_trousers {
                    Region::Trousers
                } else {
                    Region::Skin
                }
            }
            j::L_ANKLE | j::R_ANKLE => {
                let a = joints_rest[joint];
                if p.y < a.y + 0.03 {
                    Region::Shoes
                } else if self.long_trousers {
                    Region::Trousers
                } else {
                    Region::Skin
                }
            }
            j::L_FOOT | j::R_FOOT => Region::Shoes,
            _ => Region::Skin, // wrists, hands
        }
    }

    pub fn material(&self, r: Region) -> &Material {
        match r {
            Region::Skin => &self.skin,
            Region::Hair => &self.hair,
            Region::Shirt => &self.shirt,
            Region::Trousers => &self.trousers,
            Region::Shoes => &self.shoes,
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
    let w = match m.pattern {
        Pattern::Solid => 0.0,
        Pattern::Stripes { period_m, duty } => {
            let q = p.y / period_m;
            let ph = q - floor_i(q).0;
            if ph < duty {
                1.0
            } else {
                0.0
            }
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
    };
    // Fine fabric grain on top.
    let grain = 0.94 + 0.12 * value_noise3(p / 0.006, salt ^ 7);
    let mut out = [0.0f32; 3];
    for c in 0..3 {
        out[c] = ((m.base[c] + (m.second[c] - m.base[c]) * w) * grain).clamp(0.0, 255.0);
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
        let a = Subject::new(Split::Train, 5);
        assert_eq!(a, Subject::new(Split::Train, 5));
        assert_ne!(a.betas, Subject::new(Split::Val, 5).betas);
        assert!(a.betas.iter().all(|b| b.abs() <= BETA_CLIP));
    }
}
