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

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU8, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Parser;
use f2m_runtime::frame::PixelFormat;
use f2m_runtime::clock::monotonic_now_ns;
use f2m_runtime::link::{Heartbeat, Message, Status, TrackingState};
use f2m_runtime::pipeline::Pose;

mod config;
mod flash;
mod gpio;
mod link;

use config::Config;
use f2m_runtime::capture as source;
use f2m_runtime::handoff::{self, FrameInfo};
use link::{Link, LinkSpec};
use source::{CameraRequest, FrameSource, RecordingSource, SourceEvent, SourceSpec, V4lSource};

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
    /// Default 1: on the 2-core host measured (docs/firmware.md, "Threads and cold start")
    /// a second thread does not speed the edge graph up; large graphs gain.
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

/// Shared between the threads: what the status LED and status packets show.
struct Shared {
    state: AtomicU8,
    reopens: AtomicU32,
    corrupt: AtomicU32,
    gaps: AtomicU32,
    captured: AtomicU32,
    source_done: AtomicBool,
}

fn state_of(v: u8) -> TrackingState {
    TrackingState::from_u8(v).unwrap_or(TrackingState::Error)
}

/// Heartbeats and status packets before the frame loop runs (waiting for the camera,
/// loading the model), and the last status when start-up fails.
struct EarlyReporter {
    every: Duration,
    next: Instant,
}

impl EarlyReporter {
    fn new(heartbeat_ms: u64) -> Self {
        EarlyReporter { every: Duration::from_millis(heartbeat_ms), next: Instant::now() }
    }

    fn report(&mut self, link: &mut Link, state: TrackingState, code: u16, t_start: Instant) {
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

    fn finish(&mut self, link: &mut Link, state: TrackingState, code: u16) {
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
fn verify_artefacts(cfg: &Config, pk: &f2m_runtime::signing::VerifyingKey) -> Result<()> {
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
    Ok(())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    // The trust root comes from the command line only (never from the file it checks).
    let trusted = match &cli.trust {
        Some(p) => Some(f2m_runtime::signing::load_public(p).context("--trust")?),
        None => None,
    };
    if let (Some(pk), Some(cfg_path)) = (&trusted, &cli.config) {
        f2m_runtime::signing::verify(cfg_path, pk).context("refusing the configuration")?;
    }
    let cfg = Config::load(cli.config.as_deref())?.with_cli(&cli)?;
    if let Some(pk) = &trusted {
        verify_artefacts(&cfg, pk)?;
        eprintln!("fish2meshd: every artefact verified under key {}", f2m_runtime::signing::key_id(pk));
    }
    install_signal_handlers();
    let t_start = Instant::now();

    // The link first: from here on the receiver hears heartbeats and a status saying what
    // the daemon is waiting for or why it stopped (PROTOCOL.md, "Heartbeat").
    let mut link = Link::open(&cfg.link, cfg.osc, &cfg.security).context("opening the link")?;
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
    let mut early = EarlyReporter::new(cfg.heartbeat_ms);

    // Source first: a recording carries its own calibration.
    let mut recorded_calib = None;
    let mut source: Box<dyn FrameSource> = match &cfg.source {
        SourceSpec::Recording { path } => {
            let s = RecordingSource::open(path.clone(), cfg.pace, cli.looping)
                .map_err(anyhow::Error::msg)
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
                        // ENOENT when there is no device node; otherwise the state says it.
                        let code = if device.exists() { 0 } else { 2 };
                        eprintln!("fish2meshd: {e}; retrying in {backoff:?}");
                        let until = Instant::now() + backoff;
                        while Instant::now() < until {
                            early.report(&mut link, TrackingState::NoCamera, code, t_start);
                            if STOP.load(Ordering::SeqCst) {
                                eprintln!("fish2meshd: stopped while waiting for the camera ({e})");
                                early.finish(&mut link, TrackingState::NoCamera, code);
                                return Ok(());
                            }
                            std::thread::sleep(Duration::from_millis(50).min(until.saturating_duration_since(Instant::now())));
                        }
                        backoff = (backoff * 2).min(Duration::from_secs(2));
                    }
                }
            }
        }
    };
    let layout = source.layout();
    let (calib, calib_name) = match (&cfg.source, &recorded_calib, &cfg.calib) {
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
    };
    let (pipeline, report) = match builder.build(layout).and_then(|(mut p, r)| {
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
            early.finish(&mut link, TrackingState::Error, if tables { 1002 } else { 1000 });
            bail!("refusing to start with model {}: {e}{hint}", cfg.model.display());
        }
    };
    eprintln!(
        "fish2meshd: {} -> model {} ({}, {}x{}), tables {}, ready in {:.0} ms",
        source.describe(),
        cfg.model.display(),
        report.meta_variant,
        report.input_hw.1,
        report.input_hw.0,
        report.tables_from,
        report.load_ms
    );
    if let Some(note) = &cfg.model_note {
        eprintln!("fish2meshd: shipped default graph for this CPU ({note}); --model or `model` in the config picks another");
    }
    let mut filter = match cfg.filter {
        Some(p) => Some(f2m_runtime::filter::PoseFilter::new(p)?),
        None => None,
    };

    let shared = Arc::new(Shared {
        state: AtomicU8::new(TrackingState::Tracking as u8),
        reopens: AtomicU32::new(0),
        corrupt: AtomicU32::new(0),
        gaps: AtomicU32::new(0),
        captured: AtomicU32::new(0),
        source_done: AtomicBool::new(false),
    });
    let capacity = handoff::capacity_for(&layout);
    let (producer, consumer) = handoff::channel(capacity);

    // Capture thread.
    // A recording replayed as fast as possible is lossless (the reader waits for the
    // inference side); a camera or a paced recording is latest-frame-wins.
    let lossless = matches!(cfg.source, SourceSpec::Recording { .. }) && !cfg.pace;
    let cap_shared = shared.clone();
    let capture = std::thread::Builder::new()
        .name("capture".into())
        .spawn(move || {
            let mut backoff = Duration::from_millis(100);
            while !STOP.load(Ordering::SeqCst) {
                if lossless && !producer.wait_idle(Duration::from_millis(100)) {
                    continue;
                }
                let mut publish_err = None;
                let ev = source.next_frame(&mut |f| {
                    let info = FrameInfo { seq: f.seq, ts_capture_ns: f.ts_capture_ns, source_gap: f.gap };
                    if let Err(e) = producer.publish(info, f.bytes) {
                        publish_err = Some(e);
                    }
                });
                let st = source.stats();
                cap_shared.captured.store(st.frames as u32, Ordering::Relaxed);
                cap_shared.corrupt.store(st.corrupt as u32, Ordering::Relaxed);
                cap_shared.gaps.store(st.gaps as u32, Ordering::Relaxed);
                if let Some(e) = publish_err {
                    if matches!(e, handoff::PublishError::Closed) {
                        break;
                    }
                    eprintln!("fish2meshd: {e}; frame dropped");
                }
                match ev {
                    SourceEvent::Frame => {
                        backoff = Duration::from_millis(100);
                        cap_shared.state.store(TrackingState::Tracking as u8, Ordering::Relaxed);
                    }
                    SourceEvent::Dropped => {}
                    SourceEvent::End => break,
                    SourceEvent::Lost(why) => {
                        cap_shared.state.store(TrackingState::NoCamera as u8, Ordering::Relaxed);
                        eprintln!("fish2meshd: camera lost: {why}");
                        loop {
                            if STOP.load(Ordering::SeqCst) {
                                break;
                            }
                            std::thread::sleep(backoff);
                            match source.reopen() {
                                Ok(()) => {
                                    cap_shared.reopens.fetch_add(1, Ordering::Relaxed);
                                    eprintln!("fish2meshd: camera back: {}", source.describe());
                                    break;
                                }
                                Err(e) => {
                                    eprintln!("fish2meshd: reopen failed: {e}; retrying in {:?}", backoff * 2);
                                    backoff = (backoff * 2).min(Duration::from_secs(2));
                                }
                            }
                        }
                    }
                }
            }
            cap_shared.source_done.store(true, Ordering::SeqCst);
            producer.close();
            source.stats()
        })
        .context("starting the capture thread")?;

    let mut led = match &cli.led {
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
    let mut emitted = 0u64;
    let (mut send_failed, mut pipeline_failed) = (0u64, 0u64);
    let mut last_heartbeat = Instant::now() - Duration::from_secs(10);
    let mut last_state = TrackingState::Tracking;
    let mut latencies_us: Vec<u32> = Vec::with_capacity(1 << 16);
    let mut status_due = true;
    loop {
        if STOP.load(Ordering::SeqCst) {
            break;
        }
        if cfg.frames.is_some_and(|n| emitted >= n) {
            break;
        }
        let state = state_of(shared.state.load(Ordering::Relaxed));
        if let Some(l) = led.as_mut() {
            let led_state = match state {
                TrackingState::Tracking => gpio::LedState::Tracking,
                TrackingState::NoCamera => gpio::LedState::NoCamera,
                TrackingState::Error => gpio::LedState::Error,
            };
            if let Err(e) = l.update(led_state, t_start.elapsed().as_millis() as u64) {
                eprintln!("fish2meshd: {e}");
                led = None;
            }
        }
        if state != last_state {
            status_due = true;
            if let Some(f) = filter.as_mut() {
                f.reset();
            }
            last_state = state;
        }
        let now = Instant::now();
        if status_due || now - last_heartbeat >= Duration::from_millis(cfg.heartbeat_ms) {
            let st = frames.stats();
            let hb = Message::Heartbeat(Heartbeat {
                frames_captured: shared.captured.load(Ordering::Relaxed),
                frames_dropped: (st.stale_dropped as u32)
                    .saturating_add(shared.corrupt.load(Ordering::Relaxed))
                    .saturating_add(shared.gaps.load(Ordering::Relaxed)),
                uptime_ns: t_start.elapsed().as_nanos() as u64,
            });
            let status = Message::Status(Status {
                state,
                code: 0,
                frames_captured: shared.captured.load(Ordering::Relaxed),
                dropped_stale: st.stale_dropped as u32,
                dropped_corrupt: shared.corrupt.load(Ordering::Relaxed),
                camera_reopens: shared.reopens.load(Ordering::Relaxed),
            });
            for m in [hb, status] {
                if link.send(monotonic_now_ns(), &m).is_err() {
                    send_failed += 1;
                }
            }
            last_heartbeat = now;
            status_due = false;
        }
        let (info, res) = match frames.next(&layout, Duration::from_millis(100)) {
            Next::Frame(info, res) => (info, res),
            Next::Idle => continue,
            Next::Closed => break,
        };
        let mut packet = match res {
            Ok(p) => p,
            Err(e) => {
                pipeline_failed += 1;
                eprintln!("fish2meshd: frame {}: {e}", info.seq);
                continue;
            }
        };
        if let Some(f) = filter.as_mut() {
            f.apply_link_pose(&mut packet);
        }
        let ts_emit_ns = monotonic_now_ns();
        match link.send(ts_emit_ns, &Message::Pose(packet)) {
            Ok(_) => {}
            Err(e) => {
                send_failed += 1;
                if send_failed < 10 {
                    eprintln!("fish2meshd: link: {e}");
                }
            }
        }
        let lat_us = (ts_emit_ns.saturating_sub(info.ts_capture_ns) / 1000) as u32;
        if latencies_us.len() < latencies_us.capacity() {
            latencies_us.push(lat_us);
        }
        emitted += 1;
        if cli.verbose {
            eprintln!(
                "pose seq {} head-frame pelvis ({:+.3} {:+.3} {:+.3}) capture->emit {} us",
                info.seq,
                packet.joints_in_head_m[0][0],
                packet.joints_in_head_m[0][1],
                packet.joints_in_head_m[0][2],
                lat_us
            );
        }
    }
    STOP.store(true, Ordering::SeqCst);
    frames.close();
    let src_stats = capture.join().map_err(|_| anyhow::anyhow!("the capture thread panicked"))?;
    // Final status, then flush everything handed to the link.
    let st = frames.stats();
    let final_status = Message::Status(Status {
        state: state_of(shared.state.load(Ordering::Relaxed)),
        code: 0,
        frames_captured: src_stats.frames as u32,
        dropped_stale: st.stale_dropped as u32,
        dropped_corrupt: src_stats.corrupt as u32,
        camera_reopens: src_stats.reopens as u32,
    });
    if link.send(monotonic_now_ns(), &final_status).is_err() {
        send_failed += 1;
    }
    link.flush().context("flushing the link")?;
    latencies_us.sort_unstable();
    let pct = |q: f64| latencies_us.get(((latencies_us.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0);
    eprintln!(
        "fish2meshd: {emitted} poses emitted; source: {} frames, {} gaps, {} corrupt, {} reopens; stale dropped {}; pipeline errors {pipeline_failed}; link errors {send_failed}; capture->emit p50 {} us p99 {} us max {} us",
        src_stats.frames,
        src_stats.gaps,
        src_stats.corrupt,
        src_stats.reopens,
        st.stale_dropped,
        pct(0.5),
        pct(0.99),
        latencies_us.last().copied().unwrap_or(0)
    );
    // One machine-readable line for tests (tests/vm/run): key=value, rates from the
    // driver's timestamps of consecutive buffers (fps: buffers delivered, flagged ones
    // included; driver_fps: sequence numbers, i.e. the rate the driver produced).
    let stream_s = src_stats.stream_ns as f64 * 1e-9;
    let per_s = |n: u64| if stream_s > 0.0 { n as f64 / stream_s } else { 0.0 };
    eprintln!(
        "fish2meshd: capture summary: frames={} corrupt={} gaps={} reopens={} stale={} emitted={emitted} pipeline_errors={pipeline_failed} stream_s={stream_s:.3} fps={:.2} driver_fps={:.2}",
        src_stats.frames,
        src_stats.corrupt,
        src_stats.gaps,
        src_stats.reopens,
        st.stale_dropped,
        per_s(src_stats.intervals),
        per_s(src_stats.seq_steps),
    );
    Ok(())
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

/// What the send loop gets next: a frame's result, nothing yet, or the end.
enum Next {
    /// A frame's info and its pose or error, in the order the frames were taken.
    Frame(FrameInfo, Result<f2m_runtime::link::LinkPose, f2m_runtime::pipeline::PipelineError>),
    Idle,
    Closed,
}

/// Where the send loop's poses come from: inference on this thread (`workers = 1`), or
/// `workers` inference threads, each with its own fork of the pipeline (the same graph,
/// its own state), taking the newest frame from the handoff when free and copying it out
/// into its own buffer (allocated once), so capture never waits and latency stays one
/// inference plus at most one frame.
enum Frames {
    Inline {
        consumer: handoff::Consumer,
        pipeline: f2m_runtime::pipeline::Pipeline,
        pose: Pose,
        slow_ms: Option<u64>,
    },
    Workers {
        /// The handoff's consumer and how many frames were taken from it.
        consumer: Arc<std::sync::Mutex<(handoff::Consumer, u64)>>,
        results: std::sync::mpsc::Receiver<(FrameInfo, u64, Result<f2m_runtime::link::LinkPose, f2m_runtime::pipeline::PipelineError>)>,
        threads: Vec<std::thread::JoinHandle<()>>,
        /// Results that came before an earlier-taken frame's (at most one per worker;
        /// capacity reserved at start), and the order of the next one to hand out.
        pending: Vec<(FrameInfo, u64, Result<f2m_runtime::link::LinkPose, f2m_runtime::pipeline::PipelineError>)>,
        next_order: u64,
    },
}

impl Frames {
    fn workers(
        consumer: handoff::Consumer,
        pipeline: f2m_runtime::pipeline::Pipeline,
        workers: usize,
        capacity: usize,
        layout: f2m_runtime::frame::FrameLayout,
        slow_ms: Option<u64>,
    ) -> Result<Frames> {
        let consumer = Arc::new(std::sync::Mutex::new((consumer, 0u64)));
        // Bounded: a worker whose result is not yet sent waits (no queue grows).
        let (tx, results) = std::sync::mpsc::sync_channel(workers);
        let mut pipelines = Vec::with_capacity(workers);
        for _ in 1..workers {
            pipelines.push(pipeline.fork().context("starting an inference worker")?);
        }
        pipelines.push(pipeline);
        let mut threads = Vec::with_capacity(workers);
        for (i, mut p) in pipelines.into_iter().enumerate() {
            let (consumer, tx) = (consumer.clone(), tx.clone());
            let t = std::thread::Builder::new()
                .name(format!("infer-{i}"))
                .spawn(move || {
                    let mut buf = vec![0u8; capacity];
                    let mut pose = Pose::default();
                    while !STOP.load(Ordering::SeqCst) {
                        let (info, order, len) = {
                            let Ok(mut guard) = consumer.lock() else { break };
                            let (c, taken) = &mut *guard;
                            match c.take(Duration::from_millis(100)) {
                                Ok(Some(t)) => {
                                    let n = t.bytes.len().min(buf.len());
                                    buf[..n].copy_from_slice(&t.bytes[..n]);
                                    let order = *taken;
                                    *taken += 1;
                                    (t.info, order, n)
                                }
                                Ok(None) => continue,
                                Err(handoff::Closed) => break,
                            }
                        };
                        let res = p.process(&layout, &buf[..len], info.seq, info.ts_capture_ns, &mut pose);
                        if let Some(ms) = slow_ms {
                            std::thread::sleep(Duration::from_millis(ms));
                        }
                        let out = res.map(|()| p.link_packet(&pose));
                        if tx.send((info, order, out)).is_err() {
                            break;
                        }
                    }
                })
                .context("starting an inference thread")?;
            threads.push(t);
        }
        Ok(Frames::Workers { consumer, results, threads, pending: Vec::with_capacity(workers), next_order: 0 })
    }

    fn next(&mut self, layout: &f2m_runtime::frame::FrameLayout, timeout: Duration) -> Next {
        match self {
            Frames::Inline { consumer, pipeline, pose, slow_ms } => {
                let taken = match consumer.take(timeout) {
                    Ok(Some(t)) => t,
                    Ok(None) => return Next::Idle,
                    Err(handoff::Closed) => return Next::Closed,
                };
                let info = taken.info;
                let res = pipeline.process(layout, taken.bytes, info.seq, info.ts_capture_ns, pose);
                if let Some(ms) = *slow_ms {
                    std::thread::sleep(Duration::from_millis(ms));
                }
                Next::Frame(info, res.map(|()| pipeline.link_packet(pose)))
            }
            // Handed out in the order the frames were taken: a worker that finishes first
            // waits here for the one that took the earlier frame (every taken frame gives
            // a result, a pose or an error), so nothing is dropped for being late.
            Frames::Workers { results, pending, next_order, .. } => {
                let until = Instant::now() + timeout;
                loop {
                    if let Some(i) = pending.iter().position(|p| p.1 == *next_order) {
                        let (info, _, res) = pending.swap_remove(i);
                        *next_order += 1;
                        return Next::Frame(info, res);
                    }
                    match results.recv_timeout(until.saturating_duration_since(Instant::now())) {
                        Ok(r) if r.1 == *next_order => {
                            *next_order += 1;
                            return Next::Frame(r.0, r.2);
                        }
                        Ok(r) => pending.push(r),
                        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => return Next::Idle,
                        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return Next::Closed,
                    }
                }
            }
        }
    }

    fn stats(&self) -> handoff::MailboxStats {
        match self {
            Frames::Inline { consumer, .. } => consumer.stats(),
            Frames::Workers { consumer, .. } => match consumer.lock() {
                Ok(c) => c.0.stats(),
                Err(p) => p.into_inner().0.stats(),
            },
        }
    }

    /// Close the handoff (capture's publish then fails with `Closed`) and join the
    /// workers (each ends at its next take, or when its result cannot be sent).
    fn close(&mut self) {
        match self {
            Frames::Inline { consumer, .. } => consumer.close(),
            Frames::Workers { consumer, results, threads, .. } => {
                match consumer.lock() {
                    Ok(c) => c.0.close(),
                    Err(p) => p.into_inner().0.close(),
                }
                // Unblock workers waiting to send.
                while results.try_recv().is_ok() {}
                for t in threads.drain(..) {
                    while !t.is_finished() {
                        while results.try_recv().is_ok() {}
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    let _ = t.join();
                }
            }
        }
    }
}
