//! What `replay`, `profile` and `eval` share: the shipped defaults, and building a
//! pipeline for a recording (its own lens calibration, the shipped tables when they were
//! made for that lens, otherwise tables built at start).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use f2m_runtime::frame::FrameLayout;
use f2m_runtime::lens::{self, Calibration};
use f2m_runtime::pipeline::{BuildReport, Pipeline, PipelineBuilder, TableSource};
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
    /// SMPL-layout body model (`.npz`); default: the shipped open body model.
    #[arg(long)]
    pub body: Option<PathBuf>,
    /// Directory with `remap.f2mt` and `epe.f2mt` for the recording's lens; default: the
    /// shipped tables when they were made for its lens and the model, otherwise built at
    /// start.
    #[arg(long)]
    pub tables: Option<PathBuf>,
}

impl PipelineArgs {
    pub fn model(&self) -> PathBuf {
        self.model.clone().unwrap_or_else(default_model)
    }
    pub fn body(&self) -> PathBuf {
        self.body.clone().unwrap_or_else(default_body)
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

pub fn load_decoder(body: &Path) -> Result<JointDecoder> {
    let model = BodyModel::load(body).with_context(|| format!("loading the body model {}", body.display()))?;
    Ok(JointDecoder::from_body(&model))
}

/// Use the shipped `tables` only when they were made for this calibration and this
/// model; otherwise the pipeline builds its tables at start.
fn tables_for(tables: &Path, calib: &Calibration, model: &Path) -> Option<PathBuf> {
    let remap = TableFile::open(tables.join("remap.f2mt")).ok()?;
    let epe = TableFile::open(tables.join("epe.f2mt")).ok()?;
    let meta = f2m_runtime::model::meta::ModelMeta::from_onnx(model).ok()?;
    let ok = remap.header().calibration == calib.fingerprint() && epe.header().model == meta.model_id;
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
) -> Result<Built> {
    let decoder = load_decoder(body)?;
    let tables = match tables {
        Some(t) => TableSource::Dir(t.to_path_buf()),
        None => tables_for(&default_tables(), &calib, model).map_or(TableSource::Build, TableSource::Dir),
    };
    let builder = PipelineBuilder {
        model: model.to_path_buf(),
        calibration: calib,
        calibration_name: calib_name.to_string(),
        decoder,
        tables,
    };
    let (pipeline, report) = builder
        .build(layout)
        .with_context(|| format!("building the pipeline for model {}", model.display()))?;
    Ok(Built { pipeline, report })
}
