//! Why a pipeline could not be built or could not turn a frame into a pose.
//!
//! A start-up error names the artefact it is about ([`Artefact`]: the model, the remap
//! or EPE table, the calibration), where that artefact came from ([`Origin`]: a file, the
//! binary, or made at start) and its path or name, and keeps the underlying error as its
//! source: callers decide by variant (the daemon's status code and hint), never by text.
//! Messages read `<path>: <what is wrong>`, naming the field and what was expected.

use std::path::PathBuf;

use crate::epe::EpeError;
use crate::infer::EngineError;
use crate::model::meta::{EpeKind, ModelMetaError};
use crate::remap::{RemapError, RemapFrameError};
use crate::smpl::rotation::RotationError;
use crate::smpl::DecodeError;
use crate::table::{TableError, TableFileError, TableKind};

/// The artefacts a pipeline is built from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Artefact {
    /// The graph (ONNX or NNEF) and its metadata.
    Model,
    /// The fisheye -> equirect remap table.
    RemapTable,
    /// The EPE tensor's table.
    EpeTable,
    /// The lens calibration.
    Calibration,
}

impl Artefact {
    /// A remap or EPE table.
    pub fn is_table(self) -> bool {
        matches!(self, Artefact::RemapTable | Artefact::EpeTable)
    }
}

/// Where an artefact came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// A file read at start (the model, a table of a table directory, a calibration).
    File,
    /// Linked into the binary (`TableSource::Static`, `include_table!`).
    BuiltIn,
    /// Made at start from the calibration and the model (`TableSource::Build`).
    BuiltAtStart,
}

/// What is wrong with an artefact at start.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(transparent)]
    Meta(#[from] ModelMetaError),
    #[error(transparent)]
    TableFile(#[from] TableFileError),
    #[error(transparent)]
    Table(#[from] TableError),
    #[error(transparent)]
    Remap(#[from] RemapError),
    #[error(transparent)]
    Frame(#[from] RemapFrameError),
    #[error(transparent)]
    Epe(#[from] EpeError),
    #[error("kind: expected {expected}, found {found}")]
    Kind { expected: TableKind, found: TableKind },
    #[error("epe table: the model ({epe:?} EPE) needs one next to the remap table, none given")]
    NoEpeTable { epe: EpeKind },
    #[error("output `params` has {found} values, but fish2mesh.output = {form} says {expected}")]
    ParamsLen { found: usize, form: &'static str, expected: usize },
}

/// Why the model's output for one frame is not a pose.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum OutputError {
    #[error("joint {joint} rotation: {source}")]
    Rotation { joint: usize, source: RotationError },
    #[error("joint {joint} raw rotation matrix: {source}")]
    RawRotation { joint: usize, source: RotationError },
    #[error("non-finite betas or cam_t_m")]
    NonFiniteParams,
    #[error("non-finite betas")]
    NonFiniteBetas,
    #[error(transparent)]
    Decode(#[from] DecodeError),
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error("frame {seq}: {source}")]
    Frame { seq: u32, source: RemapFrameError },
    #[error("frame {seq}: the model output is not a valid pose: {source}")]
    Output { seq: u32, source: OutputError },
    /// An artefact that cannot be used: which one, where it came from, its path (or, for
    /// a calibration, its name) and why.
    #[error("{path}: {source}")]
    Setup { artefact: Artefact, origin: Origin, path: PathBuf, source: SetupError },
}

impl PipelineError {
    /// A start-up error about `artefact` from `origin` at `path`.
    pub(crate) fn setup(artefact: Artefact, origin: Origin, path: impl Into<PathBuf>, source: impl Into<SetupError>) -> Self {
        PipelineError::Setup { artefact, origin, path: path.into(), source: source.into() }
    }

    /// The artefact and its origin, for a start-up error about one.
    pub fn artefact(&self) -> Option<(Artefact, Origin)> {
        match self {
            PipelineError::Setup { artefact, origin, .. } => Some((*artefact, *origin)),
            _ => None,
        }
    }
}
