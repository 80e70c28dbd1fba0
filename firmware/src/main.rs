//! fish2meshd: the headset daemon.
//!
//! ```text
//! fish2meshd --source <v4l:/dev/videoN | recording:<path>>
//!            --link <udp:<host>:<port> | serial:<path>[@baud] | vmc:<host>:<port> | vrchat:<host>:<port>>
//!            [--config <file.toml>] [--frames N] [...]
//! ```
//!
//! Two threads: capture (the source, publishing into a latest-frame-wins handoff) and
//! inference (taking the newest frame, running the pipeline, emitting a pose packet).
//! Latency stays bounded when inference is slower than the camera: stale frames are
//! dropped and counted. A camera that disappears is reopened with exponential backoff
//! while the link keeps sending status and heartbeat packets. SIGTERM / SIGINT stop both
//! threads; every packet already handed to the link is flushed before exit.
//!
//! Files: `startup.rs` (configuration and `--trust`, link, source, pipeline, the status
//! before the first frame), `capture_thread.rs`, `frames.rs` (inference inline or on
//! `--workers` threads), `serve.rs` (the send loop and the final summary), `link.rs`,
//! `gpio.rs`, `config.rs`, `flash.rs`; this file is the command line and `run`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use f2m_runtime::pipeline::Pose;

mod capture_thread;
mod config;
mod flash;
mod frames;
mod gpio;
mod link;
mod serve;
mod startup;

use f2m_runtime::capture as source;
use f2m_runtime::handoff;
use frames::Frames;
use link::LinkSpec;
use source::SourceSpec;

#[derive(Parser, Debug)]
#[command(name = "fish2meshd", version, about = "Fish2Mesh headset daemon: fisheye frames in, SMPL joints out")]
struct Cli {
    /// `v4l:/dev/videoN` or `recording:<path>`.
    #[arg(long)]
    source: Option<SourceSpec>,
    /// `udp:<host>:<port>`, `serial:<path>[@baud]`, or an avatar app over OSC:
    /// `vmc:<host>:<port>` (VMC, e.g. 127.0.0.1:39539), `vrchat:<host>:<port>` (VRChat's
    /// OSC trackers, e.g. 127.0.0.1:9000). OSC links are loopback only unless the config
    /// says `allow_remote_osc = true`.
    #[arg(long)]
    link: Option<LinkSpec>,
    /// TOML configuration; flags given here override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Stop cleanly after this many poses.
    #[arg(long)]
    frames: Option<u64>,
    /// Model (ONNX or tract NNEF).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Lens calibration of the camera (TOML / OpenCV YAML / OCamCalib). For a recording
    /// source the recording's own calibration is used.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Joint decoder: `flash` (the blob linked into this binary; the default), an
    /// SMPL-layout body model (`.npz`), or a decoder blob file (`f2m smpl blob`).
    #[arg(long, value_name = "flash|NPZ|BLOB")]
    body: Option<config::BodySpec>,
    /// Remap and EPE tables: `flash` (linked into this binary at build time; the
    /// default), `build` (computed at start for the calibration and model), or a directory
    /// standing for the tables flash partition (`remap.f2mt`, `epe.f2mt`).
    #[arg(long, value_name = "flash|build|DIR")]
    tables: Option<config::TablesSpec>,
    /// Camera pixel format: yuyv, grey, mjpeg, rgb24.
    #[arg(long)]
    format: Option<String>,
    /// Camera frame rate.
    #[arg(long)]
    fps: Option<u32>,
    /// Replay a recording as fast as possible instead of at its recorded pace.
    #[arg(long)]
    no_pace: bool,
    /// Loop a recording source forever (soak tests; stop with --frames or SIGTERM).
    #[arg(long = "loop")]
    looping: bool,
    /// Artificial extra inference time per frame, ms (to test scheduling under load).
    #[arg(long)]
    slow_ms: Option<u64>,
    /// Inference threads for one frame (tract's intra-op pool; `threads` in the config).
    /// Default: the CPUs this process may use less one (capture and the link), shared among
    /// the workers, 1 to 8 (docs/firmware.md, "Threads and cold start").
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=64))]
    threads: Option<u16>,
    /// Inference threads working on alternating frames, each with its own fork of the
    /// pipeline (`workers` in the config; default 1). More frames per second when one
    /// inference is slower than the camera; the latency stays one inference plus a frame.
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=16))]
    workers: Option<u16>,
    /// Status LED as `<gpiochip>:<line>` (e.g. `/dev/gpiochip0:17`): steady while
    /// tracking, 1 Hz blink without camera, 4 Hz on error.
    #[arg(long)]
    led: Option<String>,
    /// Smooth the poses sent with the One Euro filter (`[filter]` in the config sets its
    /// parameters): default on for `vmc:` / `vrchat:` links, off for the joints link.
    #[arg(long, value_name = "on|off")]
    filter: Option<String>,
    /// Seal the joints link with this pre-shared key file (`f2m keygen`; owner-only,
    /// mode 0600). `key` in the config.
    #[arg(long, value_name = "FILE")]
    key: Option<PathBuf>,
    /// Send the joints link unsealed, for bring-up (`plaintext = true` in the config).
    /// Without `--key` or this, the daemon refuses to start on a udp: or serial: link.
    #[arg(long)]
    plaintext: bool,
    /// Trust only artefacts signed by this Ed25519 public key (`f2m sign-keygen`,
    /// `f2m sign`): the config file, the model, the tables directory's remap.f2mt and
    /// epe.f2mt, the body model or blob file and the calibration file must each have a
    /// valid FILE.sig, or the daemon refuses to start, naming the file. Tables and body
    /// linked into this binary are part of the binary.
    #[arg(long, value_name = "KEY.pub")]
    trust: Option<PathBuf>,
    /// Print one line per pose on stderr.
    #[arg(long, short)]
    verbose: bool,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGTERM, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
        libc::signal(libc::SIGINT, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fish2meshd: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let cfg = startup::load_config(&cli)?;
    install_signal_handlers();
    let t_start = Instant::now();

    let mut link = startup::open_link(&cfg)?;
    let mut early = startup::EarlyReporter::new(cfg.heartbeat_ms);
    // Source first: a recording carries its own calibration.
    let Some((source, recorded_calib)) = startup::open_source(&cfg, cli.looping, &mut link, &mut early, t_start)? else {
        return Ok(());
    };
    let layout = source.layout();
    let (pipeline, report) = startup::build_pipeline(&cfg, layout, recorded_calib.as_deref(), &mut link, &mut early)?;
    eprintln!("fish2meshd: {} -> {}", source.describe(), report.summary(&cfg.model));
    eprintln!(
        "fish2meshd: {} inference thread{} per frame, {} worker{}",
        cfg.threads,
        if cfg.threads == 1 { "" } else { "s" },
        cfg.workers,
        if cfg.workers == 1 { "" } else { "s" }
    );
    if let Some(w) = report.graph_from.warning() {
        eprintln!("fish2meshd: WARNING: {w}");
    }
    if let Some(note) = &cfg.model_note {
        eprintln!("fish2meshd: shipped default graph for this CPU ({note}); --model or `model` in the config picks another");
    }
    let filter = match cfg.filter {
        Some(p) => Some(f2m_runtime::filter::PoseFilter::new(p)?),
        None => None,
    };

    let shared = Arc::new(capture_thread::Shared::new());
    let capacity = handoff::capacity_for(&layout);
    let (producer, consumer) = handoff::channel(capacity);

    // A recording replayed as fast as possible is lossless (the reader waits for the
    // inference side); a camera or a paced recording is latest-frame-wins.
    let lossless = matches!(cfg.source, SourceSpec::Recording { .. }) && !cfg.pace;
    let capture = capture_thread::spawn(source, producer, shared.clone(), lossless)?;

    let led = match &cli.led {
        Some(spec) => Some(gpio::StatusLed::new(open_led(spec)?)),
        None => None,
    };

    // Inference: on this thread, or on `workers` threads that each take the newest frame
    // when free (one inference per core on alternating frames); this thread then sends.
    let mut frames = if cfg.workers <= 1 {
        Frames::Inline { consumer, pipeline, pose: Pose::default(), slow_ms: cfg.slow_ms }
    } else {
        Frames::workers(consumer, pipeline, cfg.workers, capacity, layout, cfg.slow_ms)?
    };
    let totals = serve::Loop {
        link: &mut link,
        frames: &mut frames,
        shared: &shared,
        filter,
        led,
        layout,
        max_frames: cfg.frames,
        heartbeat_ms: cfg.heartbeat_ms,
        verbose: cli.verbose,
        t_start,
    }
    .run();
    serve::finish(&mut link, &mut frames, &shared, capture, totals)
}

/// `<gpiochip path>:<line>` as an output pin through `linux-embedded-hal`.
fn open_led(spec: &str) -> Result<linux_embedded_hal::CdevPin> {
    let (chip, line) = spec
        .rsplit_once(':')
        .with_context(|| format!("--led `{spec}`: expected `<gpiochip>:<line>`"))?;
    let line: u32 = line.parse().with_context(|| format!("--led `{spec}`: line `{line}` is not a number"))?;
    let mut chip = linux_embedded_hal::gpio_cdev::Chip::new(chip).with_context(|| format!("--led: opening {chip}"))?;
    let handle = chip
        .get_line(line)
        .and_then(|l| l.request(linux_embedded_hal::gpio_cdev::LineRequestFlags::OUTPUT, 0, "fish2meshd"))
        .with_context(|| format!("--led: requesting line {line} as an output"))?;
    linux_embedded_hal::CdevPin::new(handle).context("--led: line info")
}

