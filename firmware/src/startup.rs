//! Start-up, before the first frame: the configuration (and its signatures under
//! `--trust`), the link, the frame source (a camera is waited for) and the pipeline, with
//! heartbeats and status on the link meanwhile and a status code when start-up fails.

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use f2m_runtime::capture::{CameraRequest, FrameSource, RecordingSource, SourceSpec, V4lSource};
use f2m_runtime::clock::monotonic_now_ns;
use f2m_runtime::frame::{FrameLayout, PixelFormat};
use f2m_runtime::link::{Heartbeat, Message, Status, TrackingState};
use f2m_runtime::pipeline::{BuildReport, Pipeline};
use std::sync::atomic::Ordering;

use crate::config::{self, Config};
use crate::link::Link;
use crate::{flash, Cli, STOP};

/// Heartbeats and status packets before the frame loop runs (waiting for the camera,
/// loading the model), and the last status when start-up fails.
pub struct EarlyReporter {
    every: Duration,
    next: Instant,
}

impl EarlyReporter {
    pub fn new(heartbeat_ms: u64) -> Self {
        EarlyReporter { every: Duration::from_millis(heartbeat_ms), next: Instant::now() }
    }

    pub fn report(&mut self, link: &mut Link, state: TrackingState, code: u16, t_start: Instant) {
        if Instant::now() < self.next {
            return;
        }
        self.next = Instant::now() + self.every;
        let hb = Message::Heartbeat(Heartbeat {
            frames_captured: 0,
            frames_dropped: 0,
            uptime_ns: t_start.elapsed().as_nanos() as u64,
        });
        let _ = link.send(monotonic_now_ns(), &hb);
        self.finish(link, state, code);
    }

    pub fn finish(&mut self, link: &mut Link, state: TrackingState, code: u16) {
        let st = Message::Status(Status {
            state,
            code,
            frames_captured: 0,
            dropped_stale: 0,
            dropped_corrupt: 0,
            camera_reopens: 0,
        });
        let _ = link.send(monotonic_now_ns(), &st);
        let _ = link.flush();
    }
}

/// `--trust`: every file the daemon will read as an artefact must carry a valid signature.
/// Returns whether the model's compiled form (`f2m compile`) may be used: only when it is
/// signed too (an unsigned or changed one is passed over, with a warning, for the ONNX
/// graph, which is verified).
fn verify_artefacts(cfg: &Config, pk: &f2m_runtime::signing::VerifyingKey) -> Result<bool> {
    let mut files = vec![("model", cfg.model.clone())];
    if let config::TablesSpec::Dir(d) = &cfg.tables {
        files.push(("tables", d.join("remap.f2mt")));
        files.push(("tables", d.join("epe.f2mt")));
    }
    match &cfg.body {
        config::BodySpec::Npz(p) | config::BodySpec::Blob(p) => files.push(("body", p.clone())),
        config::BodySpec::Flash => {}
    }
    if !matches!(cfg.source, SourceSpec::Recording { .. }) {
        files.push(("calibration", cfg.calib.clone()));
    }
    for (what, f) in files {
        f2m_runtime::signing::verify(&f, pk).with_context(|| format!("refusing the {what}"))?;
    }
    let compiled = f2m_runtime::infer::compiled_path(&cfg.model);
    if !compiled.exists() {
        return Ok(false);
    }
    match f2m_runtime::signing::verify(&compiled, pk) {
        Ok(()) => Ok(true),
        Err(e) => {
            eprintln!("fish2meshd: WARNING: not using the compiled graph: {e}; loading {} instead", cfg.model.display());
            Ok(false)
        }
    }
}

/// The configuration (file, then command line); under `--trust` the file and every
/// artefact it names must carry a valid signature.
pub fn load_config(cli: &Cli) -> Result<Config> {
    // The trust root comes from the command line only (never from the file it checks).
    let trusted = match &cli.trust {
        Some(p) => Some(f2m_runtime::signing::load_public(p).context("--trust")?),
        None => None,
    };
    if let (Some(pk), Some(cfg_path)) = (&trusted, &cli.config) {
        f2m_runtime::signing::verify(cfg_path, pk).context("refusing the configuration")?;
    }
    let mut cfg = Config::load(cli.config.as_deref())?.with_cli(&cli)?;
    if let Some(pk) = &trusted {
        cfg.use_compiled = verify_artefacts(&cfg, pk)?;
        eprintln!("fish2meshd: every artefact verified under key {}", f2m_runtime::signing::key_id(pk));
    }
    Ok(cfg)
}

/// The link, opened first: from here on the receiver hears heartbeats and a status
/// saying what the daemon is waiting for or why it stopped (PROTOCOL.md, "Heartbeat").
pub fn open_link(cfg: &Config) -> Result<Link> {
    let link = Link::open(&cfg.link, cfg.osc, &cfg.security).context("opening the link")?;
    match &cfg.security {
        config::Security::Sealed { key, path } => {
            eprintln!("fish2meshd: link sealed with key id {} from {}", key.id, path.display())
        }
        config::Security::Plaintext if !cfg.link.is_osc() => eprintln!(
            "fish2meshd: WARNING: the joints link is PLAINTEXT (bring-up mode): anyone on the network can read \
             and forge the wearer's poses; use --key"
        ),
        config::Security::Plaintext => {}
    }
    Ok(link)
}

/// The frame source and, for a recording, its stored calibration. A camera that is not
/// there yet is waited for (`NoCamera` on the link); `None` when the daemon is stopped
/// meanwhile.
pub fn open_source(
    cfg: &Config,
    looping: bool,
    link: &mut Link,
    early: &mut EarlyReporter,
    t_start: Instant,
) -> Result<Option<(Box<dyn FrameSource>, Option<String>)>> {
    // Source first: a recording carries its own calibration.
    let mut recorded_calib = None;
    let source: Box<dyn FrameSource> = match &cfg.source {
        SourceSpec::Recording { path } => {
            let s = RecordingSource::open(path.clone(), cfg.pace, looping)
                .context("opening the recording source")?;
            recorded_calib = Some(s.calibration_toml().to_string());
            Box::new(s)
        }
        SourceSpec::V4l { device } => {
            let pixel_format = PixelFormat::from_name(&cfg.camera.format).with_context(|| {
                format!("camera.format `{}`: expected yuyv, grey, mjpeg or rgb24", cfg.camera.format)
            })?;
            let req = CameraRequest {
                pixel_format,
                width_px: cfg.camera.width_px,
                height_px: cfg.camera.height_px,
                fps: cfg.camera.fps,
                buffers: cfg.camera.buffers,
                timeout: Duration::from_millis(cfg.camera.timeout_ms),
            };
            // A camera that is not there yet at start is waited for, like one that goes,
            // reporting `NoCamera` (with the errno) on the link meanwhile.
            let mut backoff = Duration::from_millis(100);
            loop {
                match V4lSource::open(device.clone(), req) {
                    Ok(s) => break Box::new(s),
                    Err(e) => {
                        // The errno (ENOENT when there is no device node); 0 when the
                        // device is there but unusable (the message says why).
                        let code = e.errno().map_or(0, |n| n.clamp(0, i32::from(u16::MAX)) as u16);
                        eprintln!("fish2meshd: {e}; retrying in {backoff:?}");
                        let until = Instant::now() + backoff;
                        while Instant::now() < until {
                            early.report(link, TrackingState::NoCamera, code, t_start);
                            if STOP.load(Ordering::SeqCst) {
                                eprintln!("fish2meshd: stopped while waiting for the camera ({e})");
                                early.finish(link, TrackingState::NoCamera, code);
                                return Ok(None);
                            }
                            std::thread::sleep(Duration::from_millis(50).min(until.saturating_duration_since(Instant::now())));
                        }
                        backoff = (backoff * 2).min(Duration::from_secs(2));
                    }
                }
            }
        }
    };
    Ok(Some((source, recorded_calib)))
}

/// The pipeline for frames of `layout`: the recording's stored calibration or the
/// configured one, the joint decoder and the tables. A refusal sends its status code
/// (PROTOCOL.md: 1000 the model, 1002 a table) and names what to do about built-in
/// tables, both decided by the error's artefact.
pub fn build_pipeline(
    cfg: &Config,
    layout: FrameLayout,
    recorded_calib: Option<&str>,
    link: &mut Link,
    early: &mut EarlyReporter,
) -> Result<(Pipeline, BuildReport)> {
    let (calib, calib_name) = match (&cfg.source, recorded_calib, &cfg.calib) {
        (SourceSpec::Recording { path }, Some(text), _) => {
            let name = format!("{} (stored calibration)", path.display());
            (f2m_runtime::lens::file::parse_toml(text, &name, None)?, name)
        }
        (_, _, p) => (
            f2m_runtime::lens::file::load(p).with_context(|| format!("loading {}", p.display()))?,
            p.display().to_string(),
        ),
    };
    let decoder = flash::joint_decoder(&cfg.body)?;
    let builder = f2m_runtime::pipeline::PipelineBuilder {
        model: cfg.model.clone(),
        calibration: calib,
        calibration_name: calib_name,
        decoder,
        tables: flash::table_source(&cfg.tables)?,
        use_compiled: cfg.use_compiled,
    };
    let built = match builder.build(layout).and_then(|(mut p, r)| {
        p.set_threads(cfg.threads)?;
        Ok((p, r))
    }) {
        Ok(built) => built,
        Err(e) => {
            use f2m_runtime::pipeline::Origin;
            // By the error's variant: which artefact refused, and whether it is built in.
            let refused = e.artefact().filter(|(artefact, _)| artefact.is_table());
            let tables = refused.is_some();
            let hint = match refused {
                Some((_, Origin::BuiltIn)) => "; the tables linked into this binary are for another lens or model: pass \
                         --tables <dir> (made by `f2m tables`), --tables build, or rebuild with FISH2MESHD_TABLES=<dir>",
                _ => "",
            };
            // PROTOCOL.md status codes: 1000 model failed to load, 1002 a table refused.
            early.finish(link, TrackingState::Error, if tables { 1002 } else { 1000 });
            bail!("refusing to start with model {}: {e}{hint}", cfg.model.display());
        }
    };
    Ok(built)
}
