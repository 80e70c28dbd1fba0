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
//! Live (`v4l:/dev/videoN`; the `v4l` feature): the daemon's arrangement, a capture thread and the
//! latest-frame-wins handoff (`f2m_runtime::capture`, `f2m_runtime::handoff`), at the
//! camera's own pace. `end_to_end` then runs from the buffer's V4L2 capture timestamp
//! (`CLOCK_MONOTONIC`) to after the packet is encoded, so it includes the driver, the
//! dequeue, the copy into the handoff and the wait for the pipeline. `dropped` is what really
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

mod drops;
#[cfg(feature = "v4l")]
mod live;
mod report;
mod svg;

pub use drops::simulate_stale_drops;
#[cfg(feature = "v4l")]
use live::run_live;

/// Live profiling needs V4L2 (the `v4l` feature).
#[cfg(not(feature = "v4l"))]
fn run_live(_: &Args, device: PathBuf) -> Result<()> {
    bail!("v4l:{}: {}", device.display(), crate::cmd::NO_V4L2)
}

/// Real drops of a live run: stale frames overwritten in the handoff, driver sequence gaps.
#[derive(Clone, Copy)]
pub(super) struct LiveDrops {
    pub(super) stale: u32,
    pub(super) gaps: u32,
}
use report::{print_table, summarise, summary_json};
use svg::plot_svg;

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
        println!("{}", r.summary(m));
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
