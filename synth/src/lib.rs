//! `f2m-synth`, the renderer behind `f2m synth`: a synthetic egocentric fisheye renderer
//! with exact ground truth.
//!
//! It copies nothing from the runtime: the lens maths (`lens::FastLens` in f32 per
//! vertex, `lens::Lens` in f64 for ground truth), rotations, SMPL constants and body
//! model, the YUYV/GREY encoder (`frame::from_rgb8`), recordings and the remapper are
//! `f2m_runtime`'s.
//!
//! Layers, bottom up:
//! - [`rng`]: the portable PRNG and keyed stream derivation (determinism).
//! - [`pose`]: the daily-activity pose prior (clips, smooth in time, joint limits).
//! - [`appearance`]: subjects (shape, mount, clothing), derived from (split, index).
//! - [`mount`]: the head-mounted camera's pose relative to the SMPL head joint.
//! - [`raster`]: the z-buffered triangle rasteriser through a nonlinear lens.
//! - [`scene`]: the room, clutter, a table and a held object, ray cast per pixel.
//! - [`camera`]: the renderer's fast lens path and the sensor (noise, formats).
//! - [`style`]: the randomisation families (`--style train` / `heldout`) and the lights.
//! - [`generator`]: ties them together frame by frame and fills the ground truth.
//! - [`tensors`]: the training tensors (`images.npy`, `labels.npz`, `meta.json`).
//!
//! Documented ranges and conventions: `docs/synth.md`.

pub mod appearance;
pub mod camera;
pub mod generator;
pub mod mount;
pub mod pose;
pub mod raster;
pub mod rng;
pub mod scene;
pub mod style;
pub mod tensors;
