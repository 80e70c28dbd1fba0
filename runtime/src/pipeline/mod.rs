//! The end-to-end path: one fisheye frame in, one [`Pose`] out.
//!
//! Contract:
//! - Built once ([`Pipeline::new`], or [`PipelineBuilder`] from files) from a tract
//!   [`Engine`], the remap table of the lens (from flash, a table file, or built at start
//!   for a calibration that has none), the EPE tensor (from its table, or gathered at start
//!   from the model's learned table), the compact [`JointDecoder`] and the [`Calibration`].
//!   Tables are checked against the calibration fingerprint and the model id they were
//!   made for; a mismatch refuses to build, saying which.
//! - Per frame ([`Pipeline::process`]): remap + normalise straight into the engine's input
//!   tensor -> one tract run -> decode (6D -> rotations, SMPL joints in the camera frame,
//!   the head frame through the mount extrinsics, 2D joints through the lens) into a
//!   caller-owned [`Pose`], with per-stage timings. A `rotmat229` graph (the official
//!   checkpoint) gives raw 3x3 matrices: each goes to its nearest rotation (SVD, the
//!   distance is reported in [`Pose::raw_rot_dev`]) and, as it gives no camera-frame
//!   translation, the pose is root-relative ([`Pose::root_relative`]: pelvis at the
//!   origin, no `cam_t_m`, no 2D joints). The project's own stages allocate
//!   nothing (`tests/tests/pipeline_alloc.rs` counts); tract allocates its intermediate
//!   tensors inside `run`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{Affine3A, Mat3, Vec2, Vec3};

use crate::epe::{EpeIndex, EpeSpec};
use crate::frame::FrameLayout;
use crate::infer::{Engine, Shapes, MAX_PARAMS};
use crate::lens::Calibration;
use crate::model::meta::{EpeKind, ModelMeta, OutputForm};
use crate::remap::{RemapEntry, RemapTable, Remapper};
use crate::smpl::rotation::{mat3_to_axis_angle, nearest_rotation, rot6d_to_mat3};
use crate::smpl::{JointDecoder, NUM_BETAS, NUM_JOINTS};
use crate::table::{Table, TableFile, TableKind};

mod error;
pub use error::{Artefact, Origin, OutputError, PipelineError, SetupError};

/// Remap entries owned by the pipeline: copied from a table file at start, built for a
/// calibration, or borrowed from flash (`include_bytes!`).
#[derive(Clone, Debug)]
pub enum RemapEntries {
    Owned(Vec<RemapEntry>),
    Static(&'static [RemapEntry]),
}

impl AsRef<[RemapEntry]> for RemapEntries {
    fn as_ref(&self) -> &[RemapEntry] {
        match self {
            RemapEntries::Owned(v) => v,
            RemapEntries::Static(s) => s,
        }
    }
}

/// Wall time of each stage of one frame, microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Frame decode (MJPEG) + remap + normalise into the input tensor.
    pub remap_us: f32,
    /// The tract run.
    pub infer_us: f32,
    /// 6D -> rotations, joints, head frame, 2D projection.
    pub decode_us: f32,
}

impl StageTimes {
    pub fn total_us(&self) -> f32 {
        self.remap_us + self.infer_us + self.decode_us
    }
}

/// One frame's result. The caller owns it and reuses it across frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    pub seq: u32,
    pub ts_capture_ns: u64,
    /// 24 SMPL joints, camera frame (OpenCV: x right, y down, z forward), metres.
    pub joints_in_cam_m: [Vec3; NUM_JOINTS],
    /// The same joints in the head frame, through the calibration's mount extrinsics.
    pub joints_in_head_m: [Vec3; NUM_JOINTS],
    /// The joints projected through the lens, fisheye pixels; NaN where the lens does not
    /// map the joint (behind the camera or past its field of view).
    pub joints_2d_px: [Vec2; NUM_JOINTS],
    /// Joint rotations relative to their parents; entry 0 the global orientation in the
    /// camera frame.
    pub rotations: [Mat3; NUM_JOINTS],
    pub betas: [f32; NUM_BETAS],
    /// Root translation in the camera frame, metres (zero when [`Pose::root_relative`]).
    pub cam_t_m: Vec3,
    /// The model gives no position (`rotmat229`): the joints are relative to the pelvis
    /// (`joints_in_cam_m[0] = 0`, the head-frame joints only rotated into the head axes),
    /// `cam_t_m` is zero and the 2D joints are NaN. The link sets `FLAG_ROOT_RELATIVE`.
    pub root_relative: bool,
    /// `rotmat229` only: the largest Frobenius distance `|M - R|` between a raw output
    /// matrix and its nearest rotation (0 for an orthonormal output; 0 for 6D graphs).
    pub raw_rot_dev: f32,
    /// Fraction of joints whose projection falls inside the image (0 when
    /// [`Pose::root_relative`]: no projection).
    pub in_view_fraction: f32,
    /// Bit `j` set: joint `j` projects inside the image (the link's in-view mask; 0 when
    /// [`Pose::root_relative`]).
    pub in_view_mask: u32,
    /// Mean distance, metres, between the decoded joints relative to the pelvis and the
    /// graph's `joints_aux` output; `None` when the graph has no such output.
    pub aux_disagreement_m: Option<f32>,
    /// The graph's own estimate of this frame's MPJPE, millimetres (its `error_mm`
    /// output); `None` when the graph has no error head.
    pub model_error_mm: Option<f32>,
    /// [`confidence_from_error`] of `model_error_mm` when the graph has the error head,
    /// else [`confidence_from_disagreement`] of `aux_disagreement_m`; `None`: unknown.
    pub confidence: Option<f32>,
    pub times: StageTimes,
}

/// The length scale of the confidence, metres: a disagreement of 8 cm is confidence 1/e.
pub const CONFIDENCE_SCALE_M: f32 = 0.08;

/// The confidence of a pose from the mean distance `d` (metres) between its decoded
/// pelvis-relative joints and the auxiliary joint head: `exp(-d / 0.08 m)`, 1 at full
/// agreement, strictly decreasing, in `(0, 1]` (`PROTOCOL.md`, "Confidence").
pub fn confidence_from_disagreement(d_m: f32) -> f32 {
    libm::expf(-d_m.max(0.0) / CONFIDENCE_SCALE_M).clamp(0.0, 1.0)
}

/// The confidence of a pose from the graph's own estimate `e_mm` of its MPJPE
/// (millimetres): `exp(-e / 80 mm)`, the same scale as [`confidence_from_disagreement`];
/// a non-finite estimate is confidence 0 (`PROTOCOL.md`, "Confidence").
pub fn confidence_from_error(e_mm: f32) -> f32 {
    if !e_mm.is_finite() {
        return 0.0;
    }
    libm::expf(-(e_mm.max(0.0) / 1000.0) / CONFIDENCE_SCALE_M).clamp(0.0, 1.0)
}

/// Weight of the error head in [`confidence_from_estimates`]'s weighted geometric mean
/// (the disagreement gets `1 - w`): chosen on the validation split, 2/3 ranked frames by
/// error best there (`docs/model.md`, "Confidence").
pub const CONFIDENCE_HEAD_WEIGHT: f32 = 2.0 / 3.0;

/// The confidence from both estimates, the error head's `e_mm` and the joint heads'
/// disagreement `d_m`: [`confidence_from_error`] of their weighted geometric mean
/// `e_mm^w * d_mm^(1 - w)`, `w` = [`CONFIDENCE_HEAD_WEIGHT`]. Each alone ranks frames by
/// error less well than the two together; the geometric mean keeps millimetres.
pub fn confidence_from_estimates(e_mm: f32, d_m: f32) -> f32 {
    let d_mm = (d_m * 1000.0).max(1e-3);
    let w = CONFIDENCE_HEAD_WEIGHT;
    confidence_from_error(libm::powf(e_mm.max(1e-3), w) * libm::powf(d_mm, 1.0 - w))
}

impl Default for Pose {
    fn default() -> Self {
        Pose {
            seq: 0,
            ts_capture_ns: 0,
            joints_in_cam_m: [Vec3::ZERO; NUM_JOINTS],
            joints_in_head_m: [Vec3::ZERO; NUM_JOINTS],
            joints_2d_px: [Vec2::NAN; NUM_JOINTS],
            rotations: [Mat3::IDENTITY; NUM_JOINTS],
            betas: [0.0; NUM_BETAS],
            cam_t_m: Vec3::ZERO,
            root_relative: false,
            raw_rot_dev: 0.0,
            in_view_fraction: 0.0,
            in_view_mask: 0,
            aux_disagreement_m: None,
            model_error_mm: None,
            confidence: None,
            times: StageTimes::default(),
        }
    }
}

impl Pose {
    /// Axis-angle of each rotation (radians), as SMPL files store poses.
    pub fn pose_axis_angle(&self) -> [Vec3; NUM_JOINTS] {
        let mut out = [Vec3::ZERO; NUM_JOINTS];
        for (o, r) in out.iter_mut().zip(self.rotations.iter()) {
            *o = mat3_to_axis_angle(*r).unwrap_or(Vec3::NAN);
        }
        out
    }
}


pub struct Pipeline {
    engine: Engine,
    remapper: Remapper<RemapEntries>,
    decoder: JointDecoder,
    calib: Calibration,
    head_from_cam: Affine3A,
    output: OutputForm,
    n_params: usize,
    params: [f32; MAX_PARAMS],
    frames: [Affine3A; NUM_JOINTS],
    joints_body_m: [Vec3; NUM_JOINTS],
}

impl Pipeline {
    /// Assemble from parts that were already checked against each other.
    pub fn new(
        engine: Engine,
        remapper: Remapper<RemapEntries>,
        decoder: JointDecoder,
        calib: Calibration,
    ) -> Pipeline {
        let head_from_cam = calib.cam_from_head.head_from_cam();
        let n_params = engine.n_params().min(MAX_PARAMS);
        let output = if n_params == OutputForm::Rotmat229.len() { OutputForm::Rotmat229 } else { OutputForm::Params157 };
        Pipeline {
            engine,
            remapper,
            decoder,
            calib,
            head_from_cam,
            output,
            n_params,
            params: [0.0; MAX_PARAMS],
            frames: [Affine3A::IDENTITY; NUM_JOINTS],
            joints_body_m: [Vec3::ZERO; NUM_JOINTS],
        }
    }

    pub fn calibration(&self) -> &Calibration {
        &self.calib
    }

    pub fn frame_layout(&self) -> &FrameLayout {
        self.remapper.layout()
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// A second pipeline for another thread: the same optimised graph (shared, not
    /// reloaded) with its own state and buffers, the same tables, decoder and calibration.
    /// What one inference per core on alternating frames runs on (`fish2meshd --workers`).
    pub fn fork(&self) -> Result<Pipeline, PipelineError> {
        Ok(Pipeline {
            engine: self.engine.fork()?,
            remapper: self.remapper.clone(),
            decoder: self.decoder.clone(),
            calib: self.calib.clone(),
            head_from_cam: self.head_from_cam,
            output: self.output,
            n_params: self.n_params,
            params: [0.0; MAX_PARAMS],
            frames: [Affine3A::IDENTITY; NUM_JOINTS],
            joints_body_m: [Vec3::ZERO; NUM_JOINTS],
        })
    }

    /// Intra-op inference threads ([`Engine::set_threads`]; 1, the default: this thread).
    pub fn set_threads(&mut self, n: usize) -> Result<(), PipelineError> {
        Ok(self.engine.set_threads(n)?)
    }

    /// The engine alone, e.g. to measure what tract costs outside the pipeline's stages.
    pub fn engine_mut(&mut self) -> &mut Engine {
        &mut self.engine
    }

    /// The joints-link packet of `pose` (`PROTOCOL.md`): joints in the head frame,
    /// rotations as unit quaternions with the global orientation moved into the head frame
    /// (the others are relative to their parents and unchanged), betas, the in-view mask,
    /// and the confidence ([`CONFIDENCE_UNKNOWN`](crate::link::wire::CONFIDENCE_UNKNOWN)
    /// when the graph has no `joints_aux` output). No allocation.
    pub fn link_packet(&self, pose: &Pose) -> crate::link::LinkPose {
        let head_rot = Mat3::from(self.head_from_cam.matrix3);
        let mut joints = [[0.0f32; 3]; NUM_JOINTS];
        for (o, j) in joints.iter_mut().zip(pose.joints_in_head_m.iter()) {
            *o = j.to_array();
        }
        let mut rotations = [[0.0f32; 4]; NUM_JOINTS];
        for (i, (o, r)) in rotations.iter_mut().zip(pose.rotations.iter()).enumerate() {
            let r = if i == 0 { head_rot * *r } else { *r };
            *o = glam::Quat::from_mat3(&r).normalize().to_array();
        }
        crate::link::LinkPose {
            ts_capture_ns: pose.ts_capture_ns,
            confidence: match pose.confidence {
                Some(c) if c.is_finite() => c.clamp(0.0, 1.0),
                _ => crate::link::wire::CONFIDENCE_UNKNOWN,
            },
            joints_in_head_m: joints,
            rotations: Some(rotations),
            betas: Some(pose.betas),
            root_relative: pose.root_relative,
            in_view_mask: Some(pose.in_view_mask),
        }
    }

    /// What the graph's `params` output holds.
    pub fn output_form(&self) -> OutputForm {
        self.output
    }

    /// The raw model output of the last frame (157 or 229 values).
    pub fn last_params(&self) -> &[f32] {
        self.params.get(..self.n_params).unwrap_or(&[])
    }

    /// Run one frame. `layout` is what the source says the frame is; it must match the
    /// layout the pipeline was built for.
    pub fn process(
        &mut self,
        layout: &FrameLayout,
        payload: &[u8],
        seq: u32,
        ts_capture_ns: u64,
        out: &mut Pose,
    ) -> Result<(), PipelineError> {
        let t0 = Instant::now();
        self.remapper
            .check_layout(layout)
            .map_err(|source| PipelineError::Frame { seq, source })?;
        let input = self.engine.image_mut()?;
        self.remapper
            .remap_tensor(payload, input)
            .map_err(|source| PipelineError::Frame { seq, source })?;
        let t1 = Instant::now();
        let n = self.n_params;
        if let Some(params) = self.params.get_mut(..n) {
            self.engine.run(params)?;
        }
        let t2 = Instant::now();
        self.decode(seq, out)?;
        let t3 = Instant::now();
        out.seq = seq;
        out.ts_capture_ns = ts_capture_ns;
        out.times = StageTimes {
            remap_us: (t1 - t0).as_secs_f32() * 1e6,
            infer_us: (t2 - t1).as_secs_f32() * 1e6,
            decode_us: (t3 - t2).as_secs_f32() * 1e6,
        };
        Ok(())
    }

    /// Decode `self.params` into `out` (no allocation).
    fn decode(&mut self, seq: u32, out: &mut Pose) -> Result<(), PipelineError> {
        if self.output == OutputForm::Rotmat229 {
            return self.decode_rotmat229(seq, out);
        }
        out.root_relative = false;
        out.raw_rot_dev = 0.0;
        let p = &self.params;
        for (j, r) in out.rotations.iter_mut().enumerate() {
            let mut six = [0.0f32; 6];
            six.copy_from_slice(&p[6 * j..6 * j + 6]);
            *r = rot6d_to_mat3(&six).map_err(|source| PipelineError::Output {
                seq,
                source: OutputError::Rotation { joint: j, source },
            })?;
        }
        out.betas.copy_from_slice(&p[144..154]);
        out.cam_t_m = Vec3::new(p[154], p[155], p[156]);
        if !out.cam_t_m.is_finite() || out.betas.iter().any(|b| !b.is_finite()) {
            return Err(PipelineError::Output { seq, source: OutputError::NonFiniteParams });
        }
        self.decoder
            .decode_joints_and_frames(&out.betas, &out.rotations, &mut self.joints_body_m, &mut self.frames)
            .map_err(|e| PipelineError::Output { seq, source: e.into() })?;
        let (w, h) = (self.calib.width_px as f32, self.calib.height_px as f32);
        let mut in_view = 0u32;
        let mut mask = 0u32;
        for j in 0..NUM_JOINTS {
            let in_cam = self.joints_body_m[j] + out.cam_t_m;
            out.joints_in_cam_m[j] = in_cam;
            out.joints_in_head_m[j] = self.head_from_cam.transform_point3(in_cam);
            let px = self.calib.lens.project(in_cam).unwrap_or(Vec2::NAN);
            if px.x >= 0.0 && px.y >= 0.0 && px.x < w && px.y < h {
                in_view += 1;
                mask |= 1 << j;
            }
            out.joints_2d_px[j] = px;
        }
        out.in_view_fraction = in_view as f32 / NUM_JOINTS as f32;
        out.in_view_mask = mask;
        out.aux_disagreement_m = self.engine.joints_aux().map(|aux| {
            let pelvis = out.joints_in_cam_m[0];
            let mut sum = 0.0f32;
            for (j, a) in out.joints_in_cam_m.iter().zip(aux.chunks_exact(3)) {
                sum += (*j - pelvis - Vec3::new(a[0], a[1], a[2])).length();
            }
            sum / NUM_JOINTS as f32
        });
        out.model_error_mm = self.engine.error_mm();
        out.confidence = match (out.model_error_mm, out.aux_disagreement_m) {
            (Some(e), Some(d)) => Some(confidence_from_estimates(e, d)),
            (Some(e), None) => Some(confidence_from_error(e)),
            (None, Some(d)) => Some(confidence_from_disagreement(d)),
            (None, None) => None,
        };
        Ok(())
    }

    /// `rotmat229`: 24 row-major raw matrices `[0, 216)`, betas `[216, 226)`, `pred_cam`
    /// `[226, 229)` (a weak-perspective camera of the training labels, not a translation
    /// in this camera's frame: not used). Root-relative pose (no allocation).
    fn decode_rotmat229(&mut self, seq: u32, out: &mut Pose) -> Result<(), PipelineError> {
        let p = &self.params;
        let mut dev = 0.0f32;
        for (j, r) in out.rotations.iter_mut().enumerate() {
            let mut m = [0.0f32; 9];
            m.copy_from_slice(&p[9 * j..9 * j + 9]);
            // Row-major values; glam takes columns.
            let raw = Mat3::from_cols_array(&m).transpose();
            *r = nearest_rotation(raw).map_err(|source| PipelineError::Output {
                seq,
                source: OutputError::RawRotation { joint: j, source },
            })?;
            let d = raw - *r;
            let f = (d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared()).sqrt();
            dev = dev.max(f);
        }
        out.betas.copy_from_slice(&p[216..226]);
        if out.betas.iter().any(|b| !b.is_finite()) {
            return Err(PipelineError::Output { seq, source: OutputError::NonFiniteBetas });
        }
        out.raw_rot_dev = dev;
        out.root_relative = true;
        out.cam_t_m = Vec3::ZERO;
        self.decoder
            .decode_joints_and_frames(&out.betas, &out.rotations, &mut self.joints_body_m, &mut self.frames)
            .map_err(|e| PipelineError::Output { seq, source: e.into() })?;
        let root = self.joints_body_m[0];
        for j in 0..NUM_JOINTS {
            let rel = self.joints_body_m[j] - root;
            out.joints_in_cam_m[j] = rel;
            out.joints_in_head_m[j] = self.head_from_cam.transform_vector3(rel);
            out.joints_2d_px[j] = Vec2::NAN;
        }
        // No position, so no projection: nothing can be said to be in view.
        out.in_view_fraction = 0.0;
        out.in_view_mask = 0;
        // The official checkpoint's graph has no `joints_aux`: the confidence is unknown.
        out.aux_disagreement_m = None;
        out.model_error_mm = None;
        out.confidence = None;
        Ok(())
    }
}

/// Where the remap and EPE tables come from.
#[derive(Clone, Debug)]
pub enum TableSource {
    /// Compute both at start from the calibration and the model (tens of milliseconds;
    /// for a lens that has no tables yet).
    Build,
    /// A directory standing for the tables flash partition: `remap.f2mt` and `epe.f2mt`
    /// made by `f2m tables` for this lens and model, memory-mapped.
    Dir(PathBuf),
    /// Tables linked into the binary (`include_table!`): the remap entries are used in
    /// place, without a copy.
    Static {
        remap: &'static [u8],
        epe: Option<&'static [u8]>,
        /// Where they came from, for messages (e.g. the directory they were built from).
        origin: &'static str,
    },
}

/// Where the pipeline's parts come from.
pub struct PipelineBuilder {
    pub model: PathBuf,
    pub calibration: Calibration,
    /// Name of the calibration's file, for messages.
    pub calibration_name: String,
    pub decoder: JointDecoder,
    pub tables: TableSource,
    /// Load the graph's compiled form (`<model>.nnef.tar`, `f2m compile`) when it is there
    /// and was made from this very model (its model id); else, or when `false`, the ONNX
    /// graph. Outputs are the same either way (`f2m compile` checks them).
    pub use_compiled: bool,
}

/// What the builder did, for the caller to report.
#[derive(Debug, Clone)]
pub struct BuildReport {
    pub meta_variant: String,
    /// [`ModelMeta::model_id`](crate::model::meta::ModelMeta::model_id): which weights run.
    pub model_id: u64,
    pub input_hw: (u32, u32),
    pub tables_from: String,
    /// Whether the graph came from its compiled form (`f2m compile`) or from ONNX.
    pub graph_from: crate::infer::CompiledUse,
    pub load_ms: f64,
}

impl BuildReport {
    /// The one line the tools and the daemon print when the pipeline is ready: the model,
    /// its variant and id, input size, where its graph and tables came from, load time.
    pub fn summary(&self, model: &Path) -> String {
        format!(
            "model {} ({}, id {:016x}, input {}x{}, graph: {}), tables: {}, ready in {:.0} ms",
            model.display(),
            self.meta_variant,
            self.model_id,
            self.input_hw.1,
            self.input_hw.0,
            self.graph_from.describe(),
            self.tables_from,
            self.load_ms
        )
    }
}

/// Check a remap and an EPE table (from `origin`) against the calibration and the model;
/// the EPE comes back as the tensor the engine takes.
fn checked_tables<'a>(
    origin: Origin,
    remap: (&Path, Table<'a>),
    epe: Option<(&Path, Table<'a>)>,
    meta: &ModelMeta,
    fingerprint: u64,
    tokens: usize,
    dim: usize,
) -> Result<(&'a [RemapEntry], Option<&'a [f32]>), PipelineError> {
    let (rp, rt) = remap;
    let remap_err = |e: SetupError| PipelineError::setup(Artefact::RemapTable, origin, rp, e);
    check_table(&rt, TableKind::REMAP, fingerprint, meta.input_id).map_err(remap_err)?;
    let entries = rt.as_remap_entries().map_err(|e| remap_err(e.into()))?;
    let epe = match (meta.epe, epe) {
        (EpeKind::None | EpeKind::Image, _) => None,
        (_, None) => return Err(PipelineError::setup(Artefact::EpeTable, origin, rp, SetupError::NoEpeTable { epe: meta.epe })),
        (_, Some((ep, et))) => {
            let epe_err = |e: SetupError| PipelineError::setup(Artefact::EpeTable, origin, ep, e);
            if et.kind() != TableKind::EPE {
                return Err(epe_err(SetupError::Kind { expected: TableKind::EPE, found: et.kind() }));
            }
            et.expect_model(meta.input_id).map_err(|e| epe_err(e.into()))?;
            Some(crate::epe::tensor_from_table(&et, tokens, dim).map_err(|e| epe_err(e.into()))?)
        }
    };
    Ok((entries, epe))
}

impl PipelineBuilder {
    pub fn build(self, layout: FrameLayout) -> Result<(Pipeline, BuildReport), PipelineError> {
        let t0 = Instant::now();
        let meta = ModelMeta::from_onnx(&self.model)
            .map_err(|e| PipelineError::setup(Artefact::Model, Origin::File, &self.model, e))?;
        self.build_inner(layout, meta, t0)
    }

    /// [`PipelineBuilder::build`] with the model's metadata already read (by the caller,
    /// from this builder's `model`, e.g. to pick its tables): the graph is not decoded
    /// twice at start.
    pub fn build_with_meta(self, layout: FrameLayout, meta: ModelMeta) -> Result<(Pipeline, BuildReport), PipelineError> {
        self.build_inner(layout, meta, Instant::now())
    }

    fn build_inner(
        self,
        layout: FrameLayout,
        meta: ModelMeta,
        t0: Instant,
    ) -> Result<(Pipeline, BuildReport), PipelineError> {
        let spec = meta.equirect_spec();
        let epe_spec = EpeSpec { equirect: spec, patch_px: meta.patch, bins: meta.epe_bins };
        let tokens = ((meta.input_h / meta.patch) * (meta.input_w / meta.patch)) as usize;
        let dim = meta.epe_dim as usize;
        let fingerprint = self.calibration.fingerprint();

        let remap_origin = match &self.tables {
            TableSource::Dir(_) => Origin::File,
            TableSource::Static { .. } => Origin::BuiltIn,
            TableSource::Build => Origin::BuiltAtStart,
        };
        let (entries, epe, tables_from) = match &self.tables {
            TableSource::Dir(dir) => {
                let rp = dir.join("remap.f2mt");
                let rf = TableFile::open(&rp)
                    .map_err(|e| PipelineError::setup(Artefact::RemapTable, Origin::File, &rp, e))?;
                let ep = dir.join("epe.f2mt");
                let ef = match meta.has_epe_input() {
                    false => None,
                    true => Some(
                        TableFile::open(&ep)
                            .map_err(|e| PipelineError::setup(Artefact::EpeTable, Origin::File, &ep, e))?,
                    ),
                };
                let (entries, epe) = checked_tables(
                    Origin::File,
                    (&rp, rf.table()),
                    ef.as_ref().map(|f| (ep.as_path(), f.table())),
                    &meta,
                    fingerprint,
                    tokens,
                    dim,
                )?;
                (RemapEntries::Owned(entries.to_vec()), epe.map(<[f32]>::to_vec), format!("{}", dir.display()))
            }
            TableSource::Static { remap, epe, origin } => {
                let rp = PathBuf::from(format!("{origin}/remap.f2mt (built in)"));
                let ep = PathBuf::from(format!("{origin}/epe.f2mt (built in)"));
                let rt = Table::parse(remap)
                    .map_err(|e| PipelineError::setup(Artefact::RemapTable, Origin::BuiltIn, &rp, e))?;
                let et = match epe {
                    Some(b) => Some(
                        Table::parse(b).map_err(|e| PipelineError::setup(Artefact::EpeTable, Origin::BuiltIn, &ep, e))?,
                    ),
                    None => None,
                };
                let (entries, epe) = checked_tables(
                    Origin::BuiltIn,
                    (&rp, rt),
                    et.map(|t| (ep.as_path(), t)),
                    &meta,
                    fingerprint,
                    tokens,
                    dim,
                )?;
                (RemapEntries::Static(entries), epe.map(<[f32]>::to_vec), format!("built in (from {origin})"))
            }
            TableSource::Build => {
                let table = RemapTable::build(&self.calibration, &spec).map_err(|e| {
                    PipelineError::setup(Artefact::RemapTable, Origin::BuiltAtStart, &self.calibration_name, e)
                })?;
                let entries = table.entries().to_vec();
                let epe = match meta.epe {
                    EpeKind::None | EpeKind::Image => None,
                    EpeKind::Learned2d => Some(meta.epe_table.clone()),
                    EpeKind::Sphere => {
                        let epe_err = |e| PipelineError::setup(Artefact::EpeTable, Origin::BuiltAtStart, &self.model, e);
                        let index = EpeIndex::build(&epe_spec).map_err(epe_err)?;
                        Some(index.gather(&meta.epe_table, dim).map_err(epe_err)?)
                    }
                };
                (RemapEntries::Owned(entries), epe, "built at start".to_string())
            }
        };
        let table = RemapTable::new(
            self.calibration.width_px,
            self.calibration.height_px,
            meta.input_w,
            meta.input_h,
            entries,
        )
        .map_err(|e| PipelineError::setup(Artefact::RemapTable, remap_origin, &self.calibration_name, e))?;
        // The table is the calibration's: a frame layout it does not fit is the remap
        // table's refusal.
        let remapper = Remapper::new(table, layout)
            .map_err(|e| PipelineError::setup(Artefact::RemapTable, remap_origin, &self.calibration_name, e))?;
        let shapes = Shapes {
            input_h: meta.input_h as usize,
            input_w: meta.input_w as usize,
            epe: epe.as_ref().map(|_| (tokens, dim)),
        };
        let (mut engine, graph_from) = if self.use_compiled {
            Engine::load_compiled(&self.model, shapes, meta.model_id)?
        } else {
            (Engine::load(&self.model, shapes)?, crate::infer::CompiledUse::None)
        };
        if engine.n_params() != meta.output.len() {
            return Err(PipelineError::setup(
                Artefact::Model,
                Origin::File,
                &self.model,
                SetupError::ParamsLen { found: engine.n_params(), form: meta.output.name(), expected: meta.output.len() },
            ));
        }
        if let Some(e) = &epe {
            engine.set_epe(e)?;
        }
        let report = BuildReport {
            meta_variant: meta.variant.clone(),
            model_id: meta.model_id,
            input_hw: (meta.input_h, meta.input_w),
            tables_from,
            graph_from,
            load_ms: t0.elapsed().as_secs_f64() * 1e3,
        };
        Ok((Pipeline::new(engine, remapper, self.decoder, self.calibration), report))
    }
}

fn check_table(t: &Table<'_>, kind: TableKind, calibration: u64, model: u64) -> Result<(), SetupError> {
    if t.kind() != kind {
        return Err(SetupError::Kind { expected: kind, found: t.kind() });
    }
    t.expect_calibration(calibration)?;
    // Remap tables depend on the lens only; a model id of 0 means "any model".
    if t.header().model != 0 {
        t.expect_model(model)?;
    }
    Ok(())
}
