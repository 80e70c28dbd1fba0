//! Randomisation families: which lighting, clothing-pattern and background families a
//! run draws from, so that one configuration can be held out of training.
//!
//! Contract:
//! - [`Style::Train`] (the default) and [`Style::Heldout`] draw from *disjoint* families
//!   of three factors, and share every other factor (body shape, pose, mount and its
//!   jitter, skin, hair, colours of clothes and surfaces, near occluders, sensor):
//!   - **light colour**: train on the black-body locus (2,500-9,000 K: warm to cool
//!     white); held out off the locus (green or magenta-purple tints, saturation
//!     0.35-0.75), key and fill in different tints;
//!   - **light direction**: train key light 15-88 degrees above the horizon; held out
//!     grazing (2-12 degrees) or from below (-40 to -10 degrees);
//!   - **clothing patterns** ([`super::appearance::Pattern`]): train solid, horizontal or
//!     vertical stripes, checks, value noise, gradients; held out polka dots,
//!     camouflage and diagonal stripes;
//!   - **background textures** ([`super::scene::Texture`]): train tiles, planks,
//!     carpet, concrete, noise, stripes and checkers on floors and walls, and plain
//!     colour backdrops; held out cobblestone cells, dots and chevrons on floors and
//!     walls (rooms and open spaces), no plain backdrops.
//! - [`LightRig::draw`] gives one clip's lights; the shading formulas are in
//!   [`super::raster::Light`]. Ranges: `docs/synth.md`.

use glam::Vec3;

use super::appearance::hsv;
use super::rng::Pcg32;

/// Which randomisation families a run draws from (`--style`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Style {
    /// The families used for training.
    Train,
    /// Families training never draws: a generalisation check.
    Heldout,
}

impl Style {
    pub fn name(self) -> &'static str {
        match self {
            Style::Train => "train",
            Style::Heldout => "heldout",
        }
    }
    /// Stream salt, so that the two styles never share a random stream.
    pub fn code(self) -> u64 {
        match self {
            Style::Train => 0,
            Style::Heldout => 1,
        }
    }
}

/// RGB (each channel about 1 at its peak, green 1) of a black body at `kelvin`
/// (Tanner Helland's fit of the CIE data, normalised to green = 1), 1,000-40,000 K.
pub fn blackbody_rgb(kelvin: f32) -> [f32; 3] {
    let t = kelvin.clamp(1000.0, 40000.0) / 100.0;
    let r = if t <= 66.0 {
        255.0
    } else {
        (329.699 * (t - 60.0).powf(-0.133_204_76)).clamp(0.0, 255.0)
    };
    let g = if t <= 66.0 {
        (99.470_8 * t.ln() - 161.119_57).clamp(0.0, 255.0)
    } else {
        (288.122 * (t - 60.0).powf(-0.075_514_85)).clamp(0.0, 255.0)
    };
    let b = if t >= 66.0 {
        255.0
    } else if t <= 19.0 {
        0.0
    } else {
        (138.517_73 * (t - 10.0).ln() - 305.044_8).clamp(0.0, 255.0)
    };
    let m = r.max(g).max(b).max(1.0);
    [r / m, g / m, b / m]
}

/// A light colour of the style's family, channels in `[0, 1]`, max 1.
fn light_colour(rng: &mut Pcg32, style: Style) -> [f32; 3] {
    match style {
        Style::Train => blackbody_rgb(rng.range(2500.0, 9000.0)),
        Style::Heldout => {
            // Off the black-body locus: green (hue 80-160 deg) or magenta-purple
            // (270-330 deg); hsv() takes the hue in sixths of the circle.
            let hue_deg = if rng.chance(0.5) {
                rng.range(80.0, 160.0)
            } else {
                rng.range(270.0, 330.0)
            };
            hsv(hue_deg / 60.0, rng.range(0.35, 0.75), 1.0).map(|c| c / 255.0)
        }
    }
}

fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    [c[0] * k, c[1] * k, c[2] * k]
}

/// A unit vector towards a light at `elevation` above the horizon, `azimuth` about y
/// (world frame: y up).
fn direction(elevation_rad: f32, azimuth_rad: f32) -> Vec3 {
    Vec3::new(
        elevation_rad.cos() * azimuth_rad.cos(),
        elevation_rad.sin(),
        elevation_rad.cos() * azimuth_rad.sin(),
    )
}

/// One clip's lights, in the world frame (y up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightRig {
    /// Unit vector towards the key light.
    pub key_dir: Vec3,
    /// Key colour times intensity.
    pub key_rgb: [f32; 3],
    pub fill_dir: Vec3,
    /// Zero when the clip has no fill light.
    pub fill_rgb: [f32; 3],
    pub ambient_rgb: [f32; 3],
    /// Wrap of the diffuse term: 0 a hard terminator, up to 0.6 soft.
    pub wrap: f32,
    /// Specular highlight colour (zero: matte) and its exponent.
    pub spec_rgb: [f32; 3],
    pub shininess: u32,
    /// Floor shadow of the body: darkening at its core (0-1) and penumbra width, metres.
    pub shadow_strength: f32,
    pub shadow_soft_m: f32,
}

impl LightRig {
    pub fn draw(rng: &mut Pcg32, style: Style) -> Self {
        let elevation_deg = match style {
            Style::Train => rng.range(15.0, 88.0),
            Style::Heldout => {
                if rng.chance(0.5) {
                    rng.range(2.0, 12.0)
                } else {
                    rng.range(-40.0, -10.0)
                }
            }
        };
        let azimuth = rng.range(0.0, core::f32::consts::TAU);
        let key_dir = direction(elevation_deg.to_radians(), azimuth);
        let key_i = rng.range(0.45, 1.0);
        let key_rgb = scale(light_colour(rng, style), key_i);
        // Fill: from the other side, lower and weaker, in 60% of the clips.
        let fill_el = match style {
            Style::Train => rng.range(15.0, 60.0),
            Style::Heldout => rng.range(-30.0, 12.0),
        };
        let fill_dir = direction(
            fill_el.to_radians(),
            azimuth + core::f32::consts::PI + rng.range(-1.2, 1.2),
        );
        let fill_on = rng.chance(0.6);
        let fill_i = key_i * rng.range(0.1, 0.45);
        let fill_rgb = if fill_on {
            scale(light_colour(rng, style), fill_i)
        } else {
            let _ = light_colour(rng, style);
            [0.0; 3]
        };
        let amb_i = match style {
            Style::Train => rng.range(0.2, 0.5),
            // Under-lighting leaves the floor to the ambient: a little more of it.
            Style::Heldout => rng.range(0.3, 0.6),
        };
        // Ambient: the key's colour family, or the other end of it (sky vs lamp).
        let ambient_rgb = scale(light_colour(rng, style), amb_i);
        let wrap = rng.range(0.0, 0.6);
        let spec_on = rng.chance(0.5);
        let spec_k = rng.range(0.05, 0.3);
        let spec_rgb = if spec_on {
            scale(key_rgb, spec_k * 255.0)
        } else {
            [0.0; 3]
        };
        let shininess = [8u32, 16, 32][rng.below(3) as usize];
        let shadow_strength = rng.range(0.6, 1.0);
        let shadow_soft_m = if rng.chance(0.5) {
            rng.range(0.02, 0.06) // hard: sun or a point lamp
        } else {
            rng.range(0.1, 0.3) // soft: an overcast sky or a big window
        };
        Self {
            key_dir,
            key_rgb,
            fill_dir,
            fill_rgb,
            ambient_rgb,
            wrap,
            spec_rgb,
            shininess,
            shadow_strength,
            shadow_soft_m,
        }
    }

    /// Whether light of this rig reaches the floor from the key (a floor shadow exists).
    pub fn key_from_above(&self) -> bool {
        self.key_dir.y > 0.05
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance of a colour's chromaticity from the black-body locus, as the smallest
    /// channel-ratio distance to any temperature 1,500-12,000 K.
    fn locus_distance(c: [f32; 3]) -> f32 {
        let m = c[0].max(c[1]).max(c[2]);
        let c = [c[0] / m, c[1] / m, c[2] / m];
        (15..120)
            .map(|k| {
                let b = blackbody_rgb(k as f32 * 100.0);
                let m = b[0].max(b[1]).max(b[2]);
                (0..3).map(|i| (c[i] - b[i] / m).abs()).fold(0.0, f32::max)
            })
            .fold(f32::INFINITY, f32::min)
    }

    #[test]
    fn train_and_heldout_lights_do_not_share_families() {
        let (mut rt, mut rh) = (Pcg32::new(1), Pcg32::new(2));
        for _ in 0..2000 {
            let t = LightRig::draw(&mut rt, Style::Train);
            let h = LightRig::draw(&mut rh, Style::Heldout);
            let el = |d: Vec3| d.y.asin().to_degrees();
            assert!((15.0..=88.0).contains(&el(t.key_dir)), "{t:?}");
            let eh = el(h.key_dir);
            assert!((2.0..=12.0).contains(&eh) || (-40.0..=-10.0).contains(&eh), "{h:?}");
            assert!(locus_distance(t.key_rgb) < 0.02, "train key off the locus: {t:?}");
            assert!(locus_distance(h.key_rgb) > 0.1, "held-out key on the locus: {h:?}");
            assert!(locus_distance(h.ambient_rgb) > 0.1);
        }
    }
}
