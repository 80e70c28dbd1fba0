//! What `replay`, `profile`, `eval` and `export` share: the shipped defaults, and building a
//! pipeline for a recording (its own lens calibration, the shipped tables when they were
//! made for that lens, otherwise tables built at start).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use f2m_runtime::frame::FrameLayout;
use f2m_runtime::lens::{self, Calibration};
use f2m_runtime::model::meta::ModelMeta;
use f2m_runtime::pipeline::{BuildReport, Pipeline, PipelineBuilder, TableSource};
use f2m_runtime::recording::Reader;
use f2m_runtime::smpl::{BodyModel, JointDecoder};
use f2m_runtime::table::TableFile;

/// A shipped file: relative to the current directory when it is there (a checkout),
/// else relative to this workspace's source tree.
pub fn shipped(rel: &str) -> PathBuf {
    let here = PathBuf::from(rel);
    if here.exists() {
        return here;
    }
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(rel);
    if src.exists() {
        src
    } else {
        here
    }
}

/// The pipeline's inputs on the command line, shared by `replay`, `profile` and `eval`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct PipelineArgs {
    /// Model (ONNX or tract NNEF); default: the shipped edge model.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// SMPL-layout body model (`.npz`) or joint decoder blob (`.f2mj`, `f2m smpl blob`);
    /// default: the shipped open body model (its decoder blob where only joints are
    /// needed: the same decoder, without inflating the mesh at start).
    #[arg(long)]
    pub body: Option<PathBuf>,
    /// Directory with `remap.f2mt` and `epe.f2mt` for the recording's lens; default: the
    /// shipped tables when they were made for its lens and the model, otherwise built at
    /// start.
    #[arg(long)]
    pub tables: Option<PathBuf>,
    /// Inference threads for one frame (tract's intra-op pool; 1: the calling thread).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub threads: u16,
    /// Load the ONNX graph even where its compiled form (`f2m compile`, `<model>.nnef.tar`)
    /// is there.
    #[arg(long)]
    pub no_compiled: bool,
}

impl PipelineArgs {
    pub fn model(&self) -> PathBuf {
        self.model.clone().unwrap_or_else(default_model)
    }
    pub fn body(&self) -> PathBuf {
        self.body.clone().unwrap_or_else(default_body)
    }
    /// What the joint decoder is read from: `--body`, else the shipped decoder blob
    /// (`models/body/open_body.f2mj`, made from the shipped `.npz` and checked equal to it
    /// by `tests/tests/body_blob.rs`), else the shipped `.npz`.
    pub fn decoder_body(&self) -> PathBuf {
        match &self.body {
            Some(b) => b.clone(),
            None => {
                let blob = shipped("models/body/open_body.f2mj");
                if blob.exists() {
                    blob
                } else {
                    default_body()
                }
            }
        }
    }
    /// Why the model is the one it is, when `--model` was not given.
    pub fn model_note(&self) -> Option<String> {
        match self.model {
            Some(_) => None,
            None => Some(format!("shipped default for this CPU ({}); --model picks another", default_model_and_note().1)),
        }
    }
}

/// The shipped model: of `models/edge/edge_f32.onnx` and `edge_int8.onnx`, the form tract
/// runs faster on this CPU ([`f2m_runtime::infer::default_graph`]), else the one that is
/// there.
pub fn default_model() -> PathBuf {
    default_model_and_note().0
}

fn default_model_and_note() -> (PathBuf, String) {
    f2m_runtime::infer::default_graph(
        shipped("models/edge/edge_f32.onnx"),
        shipped("models/edge/edge_int8.onnx"),
        |p| p.exists(),
    )
}

pub fn default_body() -> PathBuf {
    shipped("models/body/open_body.npz")
}

pub fn default_tables() -> PathBuf {
    shipped("models/edge/tables")
}

/// Parse a recording's stored calibration.
pub fn recording_calibration(text: &str, recording: &Path) -> Result<Calibration> {
    let name = format!("{} (stored calibration)", recording.display());
    lens::file::parse_toml(text, &name, None).with_context(|| format!("{name}: cannot parse"))
}

/// The joint decoder from a body model (`.npz`) or a decoder blob (`.f2mj`).
pub fn load_decoder(body: &Path) -> Result<JointDecoder> {
    if body.extension().is_some_and(|e| e == "f2mj") {
        let bytes = std::fs::read(body).with_context(|| format!("reading the joint decoder blob {}", body.display()))?;
        return JointDecoder::from_blob(&bytes)
            .map_err(|e| anyhow::anyhow!("{}: not a joint decoder blob: {e}", body.display()));
    }
    let model = BodyModel::load(body).with_context(|| format!("loading the body model {}", body.display()))?;
    Ok(JointDecoder::from_body(&model))
}

/// Use the shipped `tables` only when they were made for this calibration and this
/// model; otherwise the pipeline builds its tables at start.
fn tables_for(tables: &Path, calib: &Calibration, meta: &ModelMeta) -> Option<PathBuf> {
    let remap = TableFile::open(tables.join("remap.f2mt")).ok()?;
    let epe = TableFile::open(tables.join("epe.f2mt")).ok()?;
    let ok = remap.header().calibration == calib.fingerprint() && epe.header().model == meta.input_id;
    ok.then(|| tables.to_path_buf())
}

pub struct Built {
    pub pipeline: Pipeline,
    pub report: BuildReport,
}

/// Build the pipeline for frames of `layout` seen through `calib`.
pub fn build_pipeline(
    model: &Path,
    body: &Path,
    tables: Option<&Path>,
    calib: Calibration,
    calib_name: &str,
    layout: FrameLayout,
    pipe: &PipelineArgs,
) -> Result<Built> {
    let threads = pipe.threads;
    let decoder = load_decoder(body)?;
    // Read once: the tables' choice needs the model id, the builder the rest.
    let meta = ModelMeta::from_onnx(model).with_context(|| format!("building the pipeline for model {}", model.display()))?;
    let tables = match tables {
        Some(t) => TableSource::Dir(t.to_path_buf()),
        None => tables_for(&default_tables(), &calib, &meta).map_or(TableSource::Build, TableSource::Dir),
    };
    let builder = PipelineBuilder {
        model: model.to_path_buf(),
        calibration: calib,
        calibration_name: calib_name.to_string(),
        decoder,
        tables,
        use_compiled: !pipe.no_compiled,
    };
    let (mut pipeline, report) = builder
        .build_with_meta(layout, meta)
        .with_context(|| format!("building the pipeline for model {}", model.display()))?;
    pipeline.set_threads(threads as usize).with_context(|| format!("model {}", model.display()))?;
    Ok(Built { pipeline, report })
}

/// Open the recording `rec` (at least one complete frame) and build the pipeline for its
/// stored calibration and its first frame's layout, as `eval` and `export bvh` do.
pub fn open_recording_pipeline(rec: &Path, pipe: &PipelineArgs, body: &Path) -> Result<(Reader, Built)> {
    let mut reader = Reader::open(rec).with_context(|| format!("opening the recording {}", rec.display()))?;
    if reader.frame_count() == 0 {
        anyhow::bail!("{}: the recording holds no complete frame", rec.display());
    }
    let calib = recording_calibration(reader.calibration_toml(), rec)?;
    let layout = reader.read_meta(0).with_context(|| format!("{}: reading frame 0", rec.display()))?.layout;
    let name = format!("{} (stored calibration)", rec.display());
    let built = build_pipeline(&pipe.model(), body, pipe.tables.as_deref(), calib, &name, layout, pipe)?;
    Ok((reader, built))
}

/// The One Euro filter on the command line (`f2m_runtime::filter`), shared by `replay`,
/// `eval` and `export bvh`. Unset parameters keep `FilterParams::DEFAULT`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct FilterArgs {
    /// One Euro smoothing of joints and rotations: `on` or `off`. Default: on when
    /// poses go to an avatar app (`--link vmc:` / `vrchat:`), off otherwise (evaluation).
    #[arg(long, value_name = "on|off")]
    pub filter: Option<String>,
    /// Joints: cutoff at rest, Hz (lower: smoother, more lag).
    #[arg(long, value_name = "HZ")]
    pub filter_min_cutoff_hz: Option<f32>,
    /// Joints: cutoff increase per m/s of speed (higher: less lag when moving fast).
    #[arg(long)]
    pub filter_beta: Option<f32>,
    /// Rotations: cutoff at rest, Hz.
    #[arg(long, value_name = "HZ")]
    pub filter_rot_min_cutoff_hz: Option<f32>,
    /// Rotations: cutoff increase per 1/s of quaternion rate.
    #[arg(long)]
    pub filter_rot_beta: Option<f32>,
    /// Cutoff of the speed estimate (joints and rotations), Hz.
    #[arg(long, value_name = "HZ")]
    pub filter_d_cutoff_hz: Option<f32>,
}

impl FilterArgs {
    /// The filter's parameters, or `None` when it is off (`default_on` when `--filter`
    /// is not given).
    pub fn params(&self, default_on: bool) -> Result<Option<f2m_runtime::filter::FilterParams>> {
        let on = match self.filter.as_deref() {
            None => default_on,
            Some("on") => true,
            Some("off") => false,
            Some(other) => anyhow::bail!("--filter `{other}`: expected `on` or `off`"),
        };
        if !on {
            return Ok(None);
        }
        let mut p = f2m_runtime::filter::FilterParams::DEFAULT;
        let set = |dst: &mut f32, v: Option<f32>| {
            if let Some(v) = v {
                *dst = v;
            }
        };
        set(&mut p.joints.min_cutoff_hz, self.filter_min_cutoff_hz);
        set(&mut p.joints.beta, self.filter_beta);
        set(&mut p.rotations.min_cutoff_hz, self.filter_rot_min_cutoff_hz);
        set(&mut p.rotations.beta, self.filter_rot_beta);
        set(&mut p.joints.d_cutoff_hz, self.filter_d_cutoff_hz);
        set(&mut p.rotations.d_cutoff_hz, self.filter_d_cutoff_hz);
        f2m_runtime::filter::PoseFilter::new(p).map_err(|e| anyhow::anyhow!("--filter-*: {e}"))?;
        Ok(Some(p))
    }
}

/// `--link vmc:<host>:<port>` / `vrchat:<host>:<port>` and their options.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct OscArgs {
    /// Also drive an avatar app with the poses: `vmc:<host>:<port>` (VMC, e.g.
    /// 127.0.0.1:39539) or `vrchat:<host>:<port>` (VRChat's OSC trackers, e.g.
    /// 127.0.0.1:9000). Loopback only unless --allow-remote-osc (`docs/interop.md`).
    #[arg(long, value_name = "vmc:HOST:PORT|vrchat:HOST:PORT")]
    pub link: Option<String>,
    /// Allow an OSC destination that is not a loopback address (OSC is plaintext).
    #[arg(long)]
    pub allow_remote_osc: bool,
    /// VRChat tracker numbers, `part=N,...` (parts: hip, chest, left_foot, right_foot,
    /// left_knee, right_knee, left_elbow, right_elbow); default hip=1,chest=2,
    /// left_foot=3,right_foot=4,left_knee=5,right_knee=6,left_elbow=7,right_elbow=8.
    #[arg(long, value_name = "PART=N,...")]
    pub vrchat_trackers: Option<String>,
    /// VMC: height of the head frame's origin above the avatar's origin, metres.
    #[arg(long, value_name = "M", default_value_t = 1.6)]
    pub vmc_root_height_m: f32,
}

impl OscArgs {
    /// Opens the link, when one was asked for.
    pub fn open(&self) -> Result<Option<f2m_runtime::link::osc::OscLink>> {
        use f2m_runtime::link::osc::{OscLink, OscOptions, OscProtocol};
        let Some(spec) = &self.link else { return Ok(None) };
        let (protocol, peer) = if let Some(p) = spec.strip_prefix("vmc:") {
            (OscProtocol::Vmc, p)
        } else if let Some(p) = spec.strip_prefix("vrchat:") {
            (OscProtocol::VrChat, p)
        } else {
            anyhow::bail!("--link `{spec}`: expected `vmc:<host>:<port>` or `vrchat:<host>:<port>`");
        };
        let mut options = OscOptions { allow_remote: self.allow_remote_osc, root_height_m: self.vmc_root_height_m, ..Default::default() };
        if let Some(t) = &self.vrchat_trackers {
            options.trackers = f2m_runtime::link::avatar::TrackerMap::parse(t).with_context(|| format!("--vrchat-trackers `{t}`"))?;
        }
        if !options.root_height_m.is_finite() {
            anyhow::bail!("--vmc-root-height-m: expected a finite number of metres");
        }
        Ok(Some(OscLink::connect(protocol, peer, options).with_context(|| format!("--link `{spec}`"))?))
    }
}
