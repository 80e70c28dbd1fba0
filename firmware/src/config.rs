//! The daemon's configuration: a TOML file (`--config`, documented in
//! `firmware/fish2meshd.example.toml`) with command-line flags on top.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use crate::link::LinkSpec;
use f2m_runtime::capture::SourceSpec;
use f2m_runtime::config_file::FileConfig;
use crate::Cli;

/// Where the joint decoder comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum BodySpec {
    /// The decoder blob linked into the binary at build time (`firmware/build.rs`).
    Flash,
    /// An SMPL-layout body model (`.npz`; the joint decoder is derived at start).
    Npz(PathBuf),
    /// A joint decoder blob file (`f2m smpl blob`).
    Blob(PathBuf),
}

impl std::str::FromStr for BodySpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "" => Err("expected `flash`, a body model `.npz` or a decoder blob (`f2m smpl blob`)".into()),
            "flash" => Ok(BodySpec::Flash),
            p if p.ends_with(".npz") => Ok(BodySpec::Npz(PathBuf::from(p))),
            p => Ok(BodySpec::Blob(PathBuf::from(p))),
        }
    }
}

/// Where the remap and EPE tables come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TablesSpec {
    /// The tables linked into the binary at build time (`firmware/build.rs`).
    Flash,
    /// Compute them at start from the calibration and the model.
    Build,
    /// A directory standing for the tables flash partition.
    Dir(PathBuf),
}

impl std::str::FromStr for TablesSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "" => Err("expected `flash`, `build` or a directory".into()),
            "flash" => Ok(TablesSpec::Flash),
            "build" => Ok(TablesSpec::Build),
            dir => Ok(TablesSpec::Dir(PathBuf::from(dir))),
        }
    }
}

#[derive(Debug, Clone)]
pub struct CameraConfig {
    pub format: String,
    pub width_px: u32,
    pub height_px: u32,
    pub fps: u32,
    pub buffers: u32,
    pub timeout_ms: u64,
}

#[derive(Debug, Clone)]
pub struct Config {
    pub source: SourceSpec,
    pub link: LinkSpec,
    pub security: Security,
    pub model: PathBuf,
    /// Why `model` is the one it is when neither the CLI nor the file named it.
    pub model_note: Option<String>,
    pub calib: PathBuf,
    pub body: BodySpec,
    pub tables: TablesSpec,
    pub frames: Option<u64>,
    pub heartbeat_ms: u64,
    pub pace: bool,
    pub slow_ms: Option<u64>,
    /// Inference threads for one frame (`Engine::set_threads`).
    pub threads: usize,
    /// Inference threads on alternating frames (each a fork of the pipeline).
    pub workers: usize,
    pub camera: CameraConfig,
    /// The smoothing applied to poses before they are sent; `None`: off.
    pub filter: Option<f2m_runtime::filter::FilterParams>,
    pub osc: f2m_runtime::link::osc::OscOptions,
    /// Load the model's compiled form (`f2m compile`, `<model>.nnef.tar`) when it matches;
    /// under `--trust` only when it is signed too (`startup::load_config`).
    pub use_compiled: bool,
}

/// The shipped model: of `models/edge/edge_f32.onnx` and `edge_int8.onnx`, the form tract
/// runs faster on this CPU ([`f2m_runtime::infer::default_graph`]: int8 on aarch64), else
/// the one that is there; and why.
fn default_model() -> (PathBuf, String) {
    f2m_runtime::infer::default_graph(
        PathBuf::from("models/edge/edge_f32.onnx"),
        PathBuf::from("models/edge/edge_int8.onnx"),
        |p| p.exists(),
    )
}

/// How the joints link leaves the daemon.
#[derive(Debug, Clone)]
pub enum Security {
    /// Sealed with the pre-shared key read from this file (`link::secure`).
    Sealed { key: f2m_runtime::link::LinkKey, path: PathBuf },
    /// Unsealed: the OSC links (which have no security of their own, loopback by
    /// default), or the joints link for bring-up when the configuration says so.
    Plaintext,
}

pub struct Partial {
    file: FileConfig,
    path: Option<PathBuf>,
}

impl Config {
    pub fn load(path: Option<&Path>) -> Result<Partial> {
        let file = match path {
            Some(p) => FileConfig::read(p)?,
            None => FileConfig::default(),
        };
        Ok(Partial { file, path: path.map(Path::to_path_buf) })
    }
}

impl Partial {
    pub fn with_cli(self, cli: &Cli) -> Result<Config> {
        let f = self.file;
        let name = self.path.as_ref().map_or("(no config file)".to_string(), |p| p.display().to_string());
        let source = match (&cli.source, &f.source) {
            (Some(s), _) => s.clone(),
            (None, Some(s)) => s.parse().map_err(|e: String| anyhow::anyhow!("{name}: source: {e}"))?,
            (None, None) => bail!("--source is required (or `source` in the config file)"),
        };
        let link = match (&cli.link, &f.link) {
            (Some(l), _) => l.clone(),
            (None, Some(l)) => l.parse().map_err(|e: String| anyhow::anyhow!("{name}: link: {e}"))?,
            (None, None) => bail!("--link is required (or `link` in the config file)"),
        };
        // Flags override the file: `--key` or `--plaintext` on the command line wins over
        // `key` / `plaintext` in the config. A key in the config file is for the joints
        // link; an OSC link ignores it. `--key` with an OSC link is a mistake.
        let (key, plaintext) = match (&cli.key, cli.plaintext) {
            (Some(_), true) => bail!("--key and --plaintext: pick one"),
            (Some(k), false) => (Some(k.clone()), false),
            (None, true) => (None, true),
            (None, false) if link.is_osc() => (None, false),
            (None, false) => (f.key.clone(), f.plaintext.unwrap_or(false)),
        };
        let security = match (key, plaintext) {
            (Some(_), _) if link.is_osc() => bail!(
                "--key: `{}` links are OSC, which has no authentication or encryption (loopback only unless \
                 allow_remote_osc); the key seals the project's own udp: and serial: links",
                if let LinkSpec::Osc { protocol, .. } = &link { protocol.name() } else { "osc" }
            ),
            (Some(_), true) => bail!("{name}: both `key` and `plaintext = true`: pick one"),
            (Some(path), false) => {
                let key = f2m_runtime::link::secure::keyfile::load(&path)?;
                Security::Sealed { key, path }
            }
            (None, _) if link.is_osc() => Security::Plaintext,
            (None, true) => Security::Plaintext,
            (None, false) => bail!(
                "the joints link would be plaintext: anyone on the network could read the wearer's poses and forge \
                 them. Give --key FILE (made by `f2m keygen`; `key` in the config), or for bring-up --plaintext \
                 (`plaintext = true` in the config)"
            ),
        };
        let cam = f.camera.unwrap_or_default();
        let camera = CameraConfig {
            format: cli.format.clone().or(cam.format).unwrap_or_else(|| "yuyv".into()),
            width_px: cam.width_px.unwrap_or(256),
            height_px: cam.height_px.unwrap_or(256),
            fps: cli.fps.or(cam.fps).unwrap_or(30),
            buffers: cam.buffers.unwrap_or(4),
            timeout_ms: cam.timeout_ms.unwrap_or(1000),
        };
        if camera.fps == 0 || camera.buffers < 2 {
            bail!("{name}: camera.fps must be > 0 and camera.buffers >= 2");
        }
        let (model, model_note) = match cli.model.clone().or(f.model) {
            Some(m) => (m, None),
            None => {
                let (m, note) = default_model();
                (m, Some(note))
            }
        };
        let ff = f.filter.unwrap_or_default();
        let enabled = match (cli.filter.as_deref(), ff.enabled) {
            (Some("on"), _) => true,
            (Some("off"), _) => false,
            (Some(other), _) => bail!("--filter `{other}`: expected `on` or `off`"),
            (None, Some(e)) => e,
            (None, None) => link.is_osc(),
        };
        let filter = if enabled {
            let mut p = f2m_runtime::filter::FilterParams::DEFAULT;
            let set = |dst: &mut f32, v: Option<f32>| {
                if let Some(v) = v {
                    *dst = v;
                }
            };
            set(&mut p.joints.min_cutoff_hz, ff.joints_min_cutoff_hz);
            set(&mut p.joints.beta, ff.joints_beta);
            set(&mut p.rotations.min_cutoff_hz, ff.rotations_min_cutoff_hz);
            set(&mut p.rotations.beta, ff.rotations_beta);
            if let Some(d) = ff.d_cutoff_hz {
                p.joints.d_cutoff_hz = d;
                p.rotations.d_cutoff_hz = d;
            }
            f2m_runtime::filter::PoseFilter::new(p).map_err(|e| anyhow::anyhow!("{name}: [filter]: {e}"))?;
            Some(p)
        } else {
            None
        };
        let mut osc = f2m_runtime::link::osc::OscOptions {
            allow_remote: f.allow_remote_osc.unwrap_or(false),
            ..Default::default()
        };
        if let Some(t) = f.vrchat.and_then(|v| v.trackers) {
            osc.trackers = f2m_runtime::link::avatar::TrackerMap::parse(&t)
                .map_err(|e| anyhow::anyhow!("{name}: [vrchat] trackers `{t}`: {e}"))?;
        }
        if let Some(h) = f.vmc.and_then(|v| v.root_height_m) {
            if !h.is_finite() {
                bail!("{name}: [vmc] root_height_m: expected a finite number of metres");
            }
            osc.root_height_m = h;
        }
        let workers = match cli.workers.or(f.workers).unwrap_or(1) {
            n @ 1..=16 => n as usize,
            n => bail!("{name}: workers: {n}, expected 1..=16"),
        };
        Ok(Config {
            use_compiled: true,
            filter,
            osc,
            source,
            link,
            security,
            model,
            model_note,
            calib: cli.calib.clone().or(f.calib).unwrap_or_else(|| PathBuf::from("calib/default.toml")),
            body: match (&cli.body, &f.body) {
                (Some(b), _) => b.clone(),
                (None, Some(b)) => b.parse().map_err(|e: String| anyhow::anyhow!("{name}: body: {e}"))?,
                (None, None) => BodySpec::Flash,
            },
            tables: match (&cli.tables, &f.tables) {
                (Some(t), _) => t.clone(),
                (None, Some(t)) => t.parse().map_err(|e: String| anyhow::anyhow!("{name}: tables: {e}"))?,
                (None, None) => TablesSpec::Flash,
            },
            frames: cli.frames.or(f.frames),
            heartbeat_ms: f.heartbeat_ms.unwrap_or(1000).max(10),
            pace: !cli.no_pace && f.pace.unwrap_or(true),
            slow_ms: cli.slow_ms.or(f.slow_ms),
            threads: match cli.threads.or(f.threads) {
                Some(n @ 1..=64) => n as usize,
                Some(n) => bail!("{name}: threads: {n}, expected 1..=64"),
                None => default_threads(workers),
            },
            workers,
            camera,
        })
    }
}

/// Intra-op threads when neither the command line nor the config names them: the CPUs
/// this process may run on (its affinity and cgroup quota, `available_parallelism`) less
/// one, shared among the `workers`, at least 1 and at most 8. The core left over is the
/// capture thread's and the link's (and the rest of the headset's): with every core on
/// inference, the VM test's capture under emulation fell from 57-60 to 53-56 of 60 fps
/// (docs/firmware.md, "Threads and cold start").
pub fn default_threads(workers: usize) -> usize {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cpus.saturating_sub(1) / workers.max(1)).clamp(1, 8)
}
