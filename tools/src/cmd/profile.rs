//! `f2m profile <recording | v4l:/dev/videoN>`: per-stage latency of the device pipeline,
//! on recorded frames or live from a camera.
//!
//! What is measured, per frame (after `--warmup` frames that are run and not counted):
//! - `decode_remap`, `inference`, `smpl_decode`: the pipeline's own stage timers
//!   ([`f2m_runtime::pipeline::StageTimes`]).
//! - `emit`: building the link's pose packet from the [`Pose`] (joints in the head frame,
//!   quaternions, betas, as `fish2meshd` does) and encoding it into a stack buffer
//!   (`Repr::write_to`, CRC included); no socket.
//! - `end_to_end`: from the moment the frame's bytes are in memory (after the recording
//!   read, which stands in for the camera's dequeue) to after the packet is encoded.
//!
//! Histograms are HdrHistogram (1 us to 60 s, 3 significant digits) of the times as
//! measured, one sample per processed frame. No coordinated-omission correction: the
//! daemon does not queue frames behind a slow one, it drops them (latest frame wins), so
//! a slow frame costs the frames `dropped` counts below, not queueing latency. (An
//! earlier version corrected every histogram at the frame period, which for a model
//! slower than a frame filled the percentiles with frames that are never emitted.)
//!
//! Frames are run back to back, not paced. `dropped` is what a latest-frame scheduler
//! (the daemon's) would have dropped had the frames arrived at the recorded period with
//! the measured end-to-end times (a replay of the schedule, `dropped_stale`), plus the
//! frames skipped as corrupt or failed by the pipeline. `fps` is frames processed per
//! second of wall time (for `--vs`, per second of that pipeline's own end-to-end time).
//! `jitter_us` is the standard deviation of the end-to-end time, which back to back is
//! the standard deviation of the interval between consecutive emits.
//!
//! `--vs <model>` builds a second pipeline and runs both on every frame, alternating which
//! goes first, so that both see the same frames, caches and thermal state.
//!
//! Live (`v4l:/dev/videoN`): the daemon's arrangement, a capture thread and the
//! latest-frame-wins handoff (`f2m_runtime::capture`, `f2m_runtime::handoff`), at the
//! camera's own pace. `end_to_end` then runs from the buffer's V4L2 capture timestamp
//! (`CLOCK_MONOTONIC`) to after the packet is encoded, so it includes the driver, the
//! dequeue, the copy into the handoff and the wait for the pipeline; coordinated-omission
//! correction uses the frame period the driver reported. `dropped` is what really
//! happened: stale frames overwritten in the handoff, sequence gaps (frames the driver
//! lost), corrupt buffers and pipeline failures. A camera that disappears ends the run
//! with what was measured so far.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
#[cfg(feature = "v4l")]
use f2m_runtime::capture::{CameraRequest, FrameSource, SourceEvent, V4lSource};
use f2m_runtime::frame::FrameLayout;
#[cfg(feature = "v4l")]
use f2m_runtime::frame::PixelFormat;
#[cfg(feature = "v4l")]
use f2m_runtime::handoff::{self, FrameInfo};
use f2m_runtime::lens::Calibration;
use f2m_runtime::clock::monotonic_now_ns;
use f2m_runtime::link::wire::{Message, Repr, MAX_PACKET_LEN};
use f2m_runtime::pipeline::{Pipeline, Pose};
use f2m_runtime::recording::Reader;
use hdrhistogram::Histogram;
use serde_json::{json, Value};

use crate::session;

#[derive(clap::Args)]
pub struct Args {
    /// The recording (`.f2mrec`), or a live camera `v4l:/dev/videoN`.
    pub recording: String,
    #[command(flatten)]
    pub pipe: session::PipelineArgs,
    /// Frames to measure (the recording is looped when it is shorter); default: its length.
    #[arg(long)]
    pub frames: Option<u32>,
    /// Frames run before measuring (not counted).
    #[arg(long, default_value_t = 3)]
    pub warmup: u32,
    /// Write the statistics as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write a latency timeline and per-stage histograms as SVG here.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// A second model to compare against, run interleaved frame by frame.
    #[arg(long)]
    pub vs: Option<PathBuf>,
    /// Live camera: its lens calibration; the capture size is the calibration's.
    #[arg(long, default_value = "calib/default.toml")]
    pub calib: PathBuf,
    /// Live camera: pixel format (yuyv, grey, mjpeg, rgb24).
    #[arg(long, default_value = "yuyv")]
    pub format: String,
    /// Live camera: the frame rate to ask for.
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
}

/// Stage names, in table and JSON order.
pub const STAGES: [&str; 5] = ["decode_remap", "inference", "smpl_decode", "emit", "end_to_end"];
const N_STAGES: usize = STAGES.len();
const E2E: usize = N_STAGES - 1;

/// One pipeline's measurements.
struct Run {
    label: String,
    pipeline: Pipeline,
    pose: Pose,
    hist: Vec<Histogram<u64>>,
    /// Per measured frame, per stage, microseconds (for the plot and the jitter).
    per_frame_us: Vec<[f32; N_STAGES]>,
    failed: u32,
    busy_s: f64,
}

impl Run {
    fn new(label: String, pipeline: Pipeline, frames: usize) -> Result<Run> {
        let mut hist = Vec::with_capacity(N_STAGES);
        for _ in 0..N_STAGES {
            hist.push(Histogram::new_with_bounds(1, 60_000_000, 3)?);
        }
        Ok(Run { label, pipeline, pose: Pose::default(), hist, per_frame_us: Vec::with_capacity(frames), failed: 0, busy_s: 0.0 })
    }

    /// Processes one frame; `record` false during warm-up. `live`: end to end runs from
    /// the frame's capture timestamp, otherwise from now (the frame is in memory).
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        layout: &FrameLayout,
        payload: &[u8],
        seq: u32,
        ts_capture_ns: u64,
        record: bool,
        live: bool,
    ) -> Result<()> {
        let t0 = Instant::now();
        if let Err(e) = self.pipeline.process(layout, payload, seq, ts_capture_ns, &mut self.pose) {
            if record {
                self.failed += 1;
            }
            eprintln!("{}: frame seq {seq}: skipped: {e}", self.label);
            return Ok(());
        }
        let t_emit = Instant::now();
        let mut buf = [0u8; MAX_PACKET_LEN];
        let repr = Repr { sequence: seq, ts_emit_ns: 0, message: Message::Pose(self.pipeline.link_packet(&self.pose)) };
        let bytes = repr.write_to(&mut buf);
        std::hint::black_box(bytes);
        let t_end = Instant::now();
        let now_ns = monotonic_now_ns();
        if !record {
            return Ok(());
        }
        let t = self.pose.times;
        let emit_us = (t_end - t_emit).as_secs_f64() * 1e6;
        let e2e_us = match live {
            true => now_ns.saturating_sub(ts_capture_ns) as f64 * 1e-3,
            false => (t_end - t0).as_secs_f64() * 1e6,
        };
        let v = [t.remap_us, t.infer_us, t.decode_us, emit_us as f32, e2e_us as f32];
        for (h, &x) in self.hist.iter_mut().zip(v.iter()) {
            let us = (x.max(1.0) as u64).min(60_000_000);
            h.record(us).with_context(|| format!("recording {us} us"))?;
        }
        self.per_frame_us.push(v);
        self.busy_s += e2e_us * 1e-6;
        Ok(())
    }
}

/// Frames a latest-frame scheduler drops when frame `i` arrives at `i * period` and the
/// frame it takes needs `service_us[i]`.
pub fn simulate_stale_drops(service_us: &[f64], period_us: f64) -> u32 {
    let n = service_us.len();
    let (mut free_at, mut next, mut dropped) = (0.0f64, 0usize, 0u32);
    while next < n {
        let start = free_at.max(next as f64 * period_us);
        let arrived = if period_us > 0.0 { (start / period_us).floor() as usize } else { n - 1 };
        let latest = arrived.clamp(next, n - 1);
        dropped += (latest - next) as u32;
        free_at = start + service_us.get(latest).copied().unwrap_or(0.0);
        next = latest + 1;
    }
    dropped
}

struct Summary {
    stages: Vec<[u64; 6]>,
    fps: f64,
    dropped_stale: u32,
    /// Frames the camera driver lost (live only).
    gaps: u32,
    jitter_us: f64,
    frames: usize,
}

fn summarise(r: &Run, wall_s: f64, period_us: f64) -> Summary {
    let stages = r
        .hist
        .iter()
        .map(|h| {
            if h.is_empty() {
                [0; 6]
            } else {
                [h.min(), h.value_at_quantile(0.5), h.value_at_quantile(0.9), h.value_at_quantile(0.99), h.value_at_quantile(0.999), h.max()]
            }
        })
        .collect();
    let e2e: Vec<f64> = r.per_frame_us.iter().map(|v| f64::from(v[E2E])).collect();
    let n = e2e.len();
    let mean = e2e.iter().sum::<f64>() / n.max(1) as f64;
    let var = e2e.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n.max(1) as f64;
    let fps = if wall_s > 0.0 { n as f64 / wall_s } else { 0.0 };
    Summary { stages, fps, dropped_stale: simulate_stale_drops(&e2e, period_us), gaps: 0, jitter_us: var.sqrt(), frames: n }
}

fn print_table(label: &str, s: &Summary, corrupt: u32, failed: u32, live: bool) {
    println!("{label}");
    println!("  {:<13} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}", "stage (us)", "min", "p50", "p90", "p99", "p99.9", "max");
    for (name, v) in STAGES.iter().zip(&s.stages) {
        println!("  {:<13} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}", name, v[0], v[1], v[2], v[3], v[4], v[5]);
    }
    println!(
        "  {} frames, {:.1} fps sustained, jitter {:.0} us, dropped {} ({} stale{}, {} corrupt, {} failed{})",
        s.frames,
        s.fps,
        s.jitter_us,
        s.dropped_stale + s.gaps + corrupt + failed,
        s.dropped_stale,
        if live { "" } else { " at the recorded rate" },
        corrupt,
        failed,
        if live { format!(", {} lost by the driver", s.gaps) } else { String::new() }
    );
}

fn summary_json(s: &Summary, corrupt: u32, failed: u32, period_us: u64) -> Value {
    let mut stages = serde_json::Map::new();
    for (name, v) in STAGES.iter().zip(&s.stages) {
        stages.insert(
            name.to_string(),
            json!({"min_us": v[0], "p50_us": v[1], "p90_us": v[2], "p99_us": v[3], "p999_us": v[4], "max_us": v[5]}),
        );
    }
    json!({
        "stages": stages,
        "fps": s.fps,
        "dropped": s.dropped_stale + s.gaps + corrupt + failed,
        "dropped_stale": s.dropped_stale,
        "driver_gaps": s.gaps,
        "corrupt": corrupt,
        "failed": failed,
        "jitter_us": s.jitter_us,
        "frames": s.frames,
        "frame_period_us": period_us,
    })
}

/// Median interval of the capture timestamps, microseconds (33 333 when unknown).
fn frame_period_us(reader: &mut Reader) -> u64 {
    let mut ts: Vec<u64> = (0..reader.frame_count()).filter_map(|i| reader.read_meta(i).ok()).map(|m| m.ts_capture_ns).collect();
    ts.sort_unstable();
    let mut d: Vec<u64> = ts.windows(2).map(|w| w[1] - w[0]).filter(|&x| x > 0).collect();
    d.sort_unstable();
    d.get(d.len() / 2).map_or(33_333, |&ns| (ns / 1000).max(1))
}

pub fn run(a: Args) -> Result<()> {
    if let Some(device) = a.recording.strip_prefix("v4l:") {
        return run_live(&a, PathBuf::from(device));
    }
    let path = PathBuf::from(a.recording.strip_prefix("recording:").unwrap_or(&a.recording));
    let mut reader = Reader::open(&path).with_context(|| format!("opening the recording {}", path.display()))?;
    let n_total = reader.frame_count();
    if n_total == 0 {
        bail!("{}: the recording holds no complete frame", path.display());
    }
    let period_us = frame_period_us(&mut reader);
    let calib_text = reader.calibration_toml().to_string();
    let layout = reader.read_meta(0).with_context(|| format!("{}: reading frame 0", path.display()))?.layout;
    let n = a.frames.unwrap_or(n_total) as usize;
    if n == 0 {
        bail!("--frames 0: nothing to measure");
    }
    let calib = session::recording_calibration(&calib_text, &path)?;
    let mut runs = build_runs(&a, &calib, &format!("{} (stored calibration)", path.display()), layout, n)?;
    println!(
        "{}: {n_total} frames, period {period_us} us; measuring {n} frames after {} warm-up{}",
        path.display(),
        a.warmup,
        if n as u64 > u64::from(n_total) { " (looped)" } else { "" }
    );

    let mut buf = Vec::new();
    let mut corrupt = 0u32;
    let mut t_measure = None;
    let total = a.warmup as usize + n;
    for k in 0..total {
        let record = k >= a.warmup as usize;
        if record && t_measure.is_none() {
            t_measure = Some(Instant::now());
        }
        let i = (k % n_total as usize) as u32;
        let frame = match reader.read_frame(i, &mut buf) {
            Ok(f) => f,
            Err(e) if e.is_corrupt_frame() => {
                if record {
                    corrupt += 1;
                }
                eprintln!("frame {i}: skipped: {e}");
                continue;
            }
            Err(e) => return Err(e).with_context(|| format!("{}: frame {i}", path.display())),
        };
        let meta = frame.meta;
        let count = runs.len();
        for j in 0..count {
            // Alternate which pipeline goes first.
            let idx = if k % 2 == 0 { j } else { count - 1 - j };
            if let Some(r) = runs.get_mut(idx) {
                r.step(&meta.layout, frame.payload, meta.v4l2_sequence, meta.ts_capture_ns, record, false)?;
            }
        }
    }
    let wall_s = t_measure.map_or(0.0, |t| t.elapsed().as_secs_f64());

    finish(&a, &runs, wall_s, period_us, corrupt, None, &path.display().to_string())
}

/// One pipeline per model (`--model`, then `--vs`), for frames of `layout` through `calib`.
fn build_runs(a: &Args, calib: &Calibration, calib_name: &str, layout: FrameLayout, n: usize) -> Result<Vec<Run>> {
    let body = a.pipe.decoder_body();
    let mut models = vec![a.pipe.model()];
    models.extend(a.vs.clone());
    let mut runs = Vec::new();
    for m in &models {
        let built = session::build_pipeline(m, &body, a.pipe.tables.as_deref(), calib.clone(), calib_name, layout, &a.pipe)?;
        let r = built.report;
        println!(
            "model {} ({}, id {:016x}, input {}x{}, graph: {}), tables: {}, ready in {:.0} ms",
            m.display(),
            r.meta_variant,
            r.model_id,
            r.input_hw.1,
            r.input_hw.0,
            r.graph_from.describe(),
            r.tables_from,
            r.load_ms
        );
        if let Some(w) = r.graph_from.warning() {
            eprintln!("warning: {w}");
        }
        if m == &models[0] {
            if let Some(note) = a.pipe.model_note() {
                println!("  {note}");
            }
        }
        runs.push(Run::new(m.display().to_string(), built.pipeline, n)?);
    }
    Ok(runs)
}

/// Live: a capture thread feeds the latest-frame-wins handoff, the pipelines take from it.
#[cfg(not(feature = "v4l"))]
fn run_live(_: &Args, device: PathBuf) -> Result<()> {
    bail!("v4l:{}: {}", device.display(), crate::cmd::NO_V4L2)
}

#[cfg(feature = "v4l")]
fn run_live(a: &Args, device: PathBuf) -> Result<()> {
    let calib = f2m_runtime::lens::file::load(&a.calib).with_context(|| format!("loading {}", a.calib.display()))?;
    let pixel_format = PixelFormat::from_name(&a.format)
        .with_context(|| format!("--format `{}`: expected yuyv, grey, mjpeg or rgb24", a.format))?;
    if a.fps == 0 {
        bail!("--fps 0: expected a frame rate > 0");
    }
    let request = CameraRequest {
        pixel_format,
        width_px: calib.width_px,
        height_px: calib.height_px,
        fps: a.fps,
        buffers: 4,
        timeout: std::time::Duration::from_secs(1),
    };
    let mut source = V4lSource::open(device.clone(), request).map_err(anyhow::Error::msg)?;
    let layout = source.layout();
    let fps = if source.fps() > 0.0 { source.fps() } else { f64::from(a.fps) };
    let period_us = (1e6 / fps).round() as u64;
    let n = a.frames.unwrap_or(100) as usize;
    if n == 0 {
        bail!("--frames 0: nothing to measure");
    }
    let mut runs = build_runs(a, &calib, &a.calib.display().to_string(), layout, n)?;
    println!("{}: {}; measuring {n} frames after {} warm-up", device.display(), source.describe(), a.warmup);

    let (producer, mut consumer) = handoff::channel(handoff::capacity_for(&layout));
    let capture = std::thread::Builder::new()
        .name("capture".into())
        .spawn(move || {
            let mut lost = None;
            loop {
                let mut closed = false;
                let ev = source.next_frame(&mut |f| {
                    let info = FrameInfo { seq: f.seq, ts_capture_ns: f.ts_capture_ns, source_gap: f.gap };
                    if let Err(handoff::PublishError::Closed) = producer.publish(info, f.bytes) {
                        closed = true;
                    }
                });
                match ev {
                    _ if closed => break,
                    SourceEvent::Frame | SourceEvent::Dropped => {}
                    SourceEvent::End => break,
                    SourceEvent::Lost(why) => {
                        lost = Some(why);
                        break;
                    }
                }
            }
            producer.close();
            (source.stats(), lost)
        })
        .context("starting the capture thread")?;

    let mut t_measure = None;
    let mut stale_at_start = 0u64;
    let total = a.warmup as usize + n;
    let mut k = 0usize;
    let mut timed_out = false;
    while k < total {
        if k == a.warmup as usize {
            stale_at_start = consumer.stats().stale_dropped;
        }
        let taken = match consumer.take(std::time::Duration::from_secs(3)) {
            Ok(Some(t)) => t,
            Ok(None) => {
                timed_out = true;
                break;
            }
            Err(handoff::Closed) => break,
        };
        let record = k >= a.warmup as usize;
        if record && t_measure.is_none() {
            t_measure = Some(Instant::now());
        }
        let info = taken.info;
        let count = runs.len();
        for j in 0..count {
            let idx = if k % 2 == 0 { j } else { count - 1 - j };
            if let Some(r) = runs.get_mut(idx) {
                r.step(&layout, taken.bytes, info.seq, info.ts_capture_ns, record, true)?;
            }
        }
        k += 1;
    }
    let wall_s = t_measure.map_or(0.0, |t| t.elapsed().as_secs_f64());
    let stale = consumer.stats().stale_dropped.saturating_sub(stale_at_start);
    consumer.close();
    let (stats, lost) = capture.join().map_err(|_| anyhow::anyhow!("the capture thread panicked"))?;
    if let Some(why) = &lost {
        eprintln!("{}: camera lost after {k} frames: {why}; reporting what was measured", device.display());
    }
    if timed_out {
        eprintln!("{}: no frame for 3 s after {k} frames; reporting what was measured", device.display());
    }
    println!(
        "{}: {} frames captured at {fps:.2} fps (driver), {} lost by the driver, {} corrupt buffers (whole run, warm-up included)",
        device.display(),
        stats.frames,
        stats.gaps,
        stats.corrupt
    );
    let drops = LiveDrops { stale: stale as u32, gaps: stats.gaps as u32 };
    finish(a, &runs, wall_s, period_us, stats.corrupt as u32, Some(drops), &device.display().to_string())
}

/// Real drops of a live run: stale frames overwritten in the handoff, driver sequence gaps.
#[derive(Clone, Copy)]
struct LiveDrops {
    stale: u32,
    gaps: u32,
}

/// Tables, ratios, JSON and plot of the runs.
fn finish(a: &Args, runs: &[Run], wall_s: f64, period_us: u64, corrupt: u32, live: Option<LiveDrops>, what: &str) -> Result<()> {
    let mut summaries = Vec::new();
    for r in runs {
        let own_s = if runs.len() > 1 { r.busy_s } else { wall_s };
        let mut s = summarise(r, own_s, period_us as f64);
        if let Some(l) = live {
            s.dropped_stale = l.stale;
            s.gaps = l.gaps;
        }
        print_table(&format!("model {}", r.label), &s, corrupt, r.failed, live.is_some());
        summaries.push(s);
    }
    if let (Some(s0), Some(s1)) = (summaries.first(), summaries.get(1)) {
        println!("ratios ({} / {})", runs[1].label, runs[0].label);
        println!("  {:<13} {:>9} {:>9}", "stage", "p50", "p99");
        for (name, (a0, a1)) in STAGES.iter().zip(s0.stages.iter().zip(&s1.stages)) {
            println!("  {:<13} {:>9.3} {:>9.3}", name, ratio(a1[1], a0[1]), ratio(a1[3], a0[3]));
        }
    }
    if runs.iter().all(|r| r.per_frame_us.is_empty()) {
        bail!("no frame of {what} could be processed");
    }

    if let Some(p) = &a.json {
        let mut root = match summaries.first() {
            Some(s) => summary_json(s, corrupt, runs[0].failed, period_us),
            None => json!({}),
        };
        if let Value::Object(m) = &mut root {
            m.insert("model".into(), json!(runs[0].label));
            if let (Some(s1), Some(r1), Some(s0)) = (summaries.get(1), runs.get(1), summaries.first()) {
                let mut vs = summary_json(s1, corrupt, r1.failed, period_us);
                if let Value::Object(v) = &mut vs {
                    v.insert("model".into(), json!(r1.label));
                }
                m.insert("vs".into(), vs);
                let mut ratios = serde_json::Map::new();
                for (name, (a0, a1)) in STAGES.iter().zip(s0.stages.iter().zip(&s1.stages)) {
                    ratios.insert(name.to_string(), json!({"p50": ratio(a1[1], a0[1]), "p99": ratio(a1[3], a0[3])}));
                }
                m.insert("ratios".into(), Value::Object(ratios));
            }
        }
        std::fs::write(p, serde_json::to_string_pretty(&root)?).with_context(|| format!("writing {}", p.display()))?;
        println!("json: {}", p.display());
    }
    if let Some(p) = &a.plot {
        let svg = plot_svg(runs);
        std::fs::write(p, svg).with_context(|| format!("writing {}", p.display()))?;
        println!("plot: {}", p.display());
    }
    Ok(())
}

fn ratio(num: u64, den: u64) -> f64 {
    if den == 0 {
        f64::NAN
    } else {
        num as f64 / den as f64
    }
}

const COLOURS: [&str; N_STAGES] = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#d62728"];

/// A hand-written SVG: per run, a timeline (one line per stage, frame index against
/// microseconds) and one histogram per stage (40 linear bins between min and max).
fn plot_svg(runs: &[Run]) -> String {
    let (w, tl_h, hist_h, pad) = (960.0f64, 260.0f64, 140.0f64, 50.0f64);
    let block_h = tl_h + hist_h + 3.0 * pad;
    let total_h = block_h * runs.len() as f64;
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{total_h}" font-family="sans-serif" font-size="11">"#);
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    for (ri, r) in runs.iter().enumerate() {
        let y0 = ri as f64 * block_h + pad;
        let _ = writeln!(s, r#"<text x="{pad}" y="{}" font-size="13">{} : latency per frame (us)</text>"#, y0 - 15.0, xml(&r.label));
        let n = r.per_frame_us.len();
        let ymax = r.per_frame_us.iter().flat_map(|v| v.iter()).fold(1.0f32, |m, &x| m.max(x)) as f64;
        let (x_l, x_r) = (pad, w - pad);
        let _ = writeln!(s, r##"<rect x="{x_l}" y="{y0}" width="{}" height="{tl_h}" fill="none" stroke="#888"/>"##, x_r - x_l);
        for t in 0..=4 {
            let v = ymax * f64::from(t) / 4.0;
            let y = y0 + tl_h - tl_h * f64::from(t) / 4.0;
            let _ = writeln!(s, r##"<text x="{}" y="{}" text-anchor="end">{:.0}</text><line x1="{x_l}" x2="{x_r}" y1="{y}" y2="{y}" stroke="#eee"/>"##, x_l - 4.0, y + 4.0, v);
        }
        let _ = writeln!(s, r#"<text x="{x_r}" y="{}" text-anchor="end">frame (0..{})</text>"#, y0 + tl_h + 14.0, n.saturating_sub(1));
        for (st, colour) in COLOURS.iter().enumerate() {
            let mut pts = String::new();
            for (i, v) in r.per_frame_us.iter().enumerate() {
                let x = x_l + (x_r - x_l) * i as f64 / (n.max(2) - 1) as f64;
                let y = y0 + tl_h - tl_h * f64::from(v[st]) / ymax;
                let _ = write!(pts, "{x:.1},{y:.1} ");
            }
            let _ = writeln!(s, r#"<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="1.2"/>"#);
            let _ = writeln!(s, r#"<text x="{}" y="{}" fill="{colour}">{}</text>"#, x_l + 10.0 + 120.0 * st as f64, y0 + 14.0, STAGES[st]);
        }
        // Histograms.
        let hy = y0 + tl_h + 2.0 * pad;
        let hw = (w - 2.0 * pad) / N_STAGES as f64;
        for (st, colour) in COLOURS.iter().enumerate() {
            let vals: Vec<f64> = r.per_frame_us.iter().map(|v| f64::from(v[st])).collect();
            let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let hx = pad + hw * st as f64;
            let _ = writeln!(s, r#"<text x="{hx}" y="{}">{} (us)</text>"#, hy - 6.0, STAGES[st]);
            let _ = writeln!(s, r##"<rect x="{hx}" y="{hy}" width="{}" height="{hist_h}" fill="none" stroke="#888"/>"##, hw - 10.0);
            if vals.is_empty() || !lo.is_finite() {
                continue;
            }
            const BINS: usize = 40;
            let mut bins = [0u32; BINS];
            let span = (hi - lo).max(1e-9);
            for v in &vals {
                let b = (((v - lo) / span) * BINS as f64).floor() as usize;
                if let Some(c) = bins.get_mut(b.min(BINS - 1)) {
                    *c += 1;
                }
            }
            let top = bins.iter().copied().max().unwrap_or(1).max(1) as f64;
            let bw = (hw - 10.0) / BINS as f64;
            for (b, &c) in bins.iter().enumerate() {
                let bh = hist_h * f64::from(c) / top;
                let _ = writeln!(s, r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{colour}"/>"#, hx + bw * b as f64, hy + hist_h - bh, bw.max(0.5), bh);
            }
            let _ = writeln!(s, r#"<text x="{hx}" y="{}">{lo:.0}</text><text x="{}" y="{}" text-anchor="end">{hi:.0}</text>"#, hy + hist_h + 12.0, hx + hw - 10.0, hy + hist_h + 12.0);
        }
    }
    s.push_str("</svg>\n");
    s
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::simulate_stale_drops;

    #[test]
    fn stale_drops_follow_the_latest_frame_schedule() {
        // Fast enough: nothing dropped.
        assert_eq!(simulate_stale_drops(&[10.0; 8], 33.0), 0);
        // Frame 0 takes 2.5 periods: frames 1 and 2 arrive meanwhile, 1 is superseded by 2.
        assert_eq!(simulate_stale_drops(&[82.5, 10.0, 10.0, 10.0], 33.0), 1);
        // Every frame takes 3.5 periods: starts at frames 0, 3, 6, 8; 1, 2, 4, 5, 7 go.
        assert_eq!(simulate_stale_drops(&[115.0; 9], 33.0), 5);
    }
}
