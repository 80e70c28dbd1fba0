//! `f2m replay <recording>`: run recorded frames through the device pipeline.
//!
//! One JSON line per frame (`--out`), skeleton overlays (`--overlay`: prediction in
//! green, ground truth in red when the recording has it), a per-frame summary and the
//! latency on stdout, MPJPE / PA-MPJPE at the end when there is ground truth. Corrupt
//! frames are skipped, counted and reported; the run goes on. `--link vmc:HOST:PORT` /
//! `vrchat:HOST:PORT` also drives an avatar app with the poses (`docs/interop.md`),
//! smoothed by the One Euro filter unless `--filter off`; the JSON lines then also carry
//! `link_joints_in_head_m`, the joints as sent (after the filter).

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use f2m_runtime::metrics::{mpjpe, pa_mpjpe};
use f2m_runtime::pipeline::Pose;
use f2m_runtime::recording::{to_rgb8, Reader};
use glam::Vec3;
use hdrhistogram::Histogram;
use serde_json::json;

use crate::draw::{Canvas, SMPL_PARENTS};
use crate::session;

#[derive(clap::Args)]
pub struct Args {
    /// The recording (`.f2mrec`).
    pub recording: PathBuf,
    #[command(flatten)]
    pub pipe: session::PipelineArgs,
    /// Write one JSON line per frame here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write PNG overlays (fisheye frame + skeletons) into this directory.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Stop after this many frames.
    #[arg(long)]
    pub frames: Option<u32>,
    /// No per-frame lines on stdout (the summary is still printed).
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub osc: session::OscArgs,
    #[command(flatten)]
    pub filter: session::FilterArgs,
}

/// A per-frame line on stdout, above the progress bar when there is one (indicatif drops
/// `println` on a hidden bar, i.e. when the output is not a terminal).
fn out_line(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        println!("{line}");
    } else {
        bar.println(line);
    }
}

/// A warning on stderr, kept visible whether or not the bar is drawn.
fn warn_line(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.suspend(|| eprintln!("{line}"));
    }
}

fn v3(v: &[Vec3]) -> Vec<[f32; 3]> {
    v.iter().map(|p| p.to_array()).collect()
}

/// The per-frame line on stdout.
fn status_line(pose: &Pose, err_line: &str) -> String {
    let t = pose.times;
    let head = pose.joints_in_cam_m[15];
    let lw = pose.joints_in_cam_m[20];
    let rw = pose.joints_in_cam_m[21];
    format!(
        "seq {:5}  pelvis ({:+.2} {:+.2} {:+.2}) m  head z {:+.2}  wrists L ({:+.2} {:+.2} {:+.2}) R ({:+.2} {:+.2} {:+.2})  remap {:6.0} us  infer {:7.0} us  decode {:4.0} us{}",
        pose.seq,
        pose.joints_in_cam_m[0].x, pose.joints_in_cam_m[0].y, pose.joints_in_cam_m[0].z,
        head.z, lw.x, lw.y, lw.z, rw.x, rw.y, rw.z,
        t.remap_us, t.infer_us, t.decode_us, err_line
    )
}

/// The `--out` JSON line of one pose; `link`: the pose as the link sends it (filtered),
/// when an avatar link or the filter is on.
fn json_line(pose: &Pose, link: Option<&f2m_runtime::link::LinkPose>) -> serde_json::Value {
    let t = pose.times;
    let aa = pose.pose_axis_angle();
    let j2d: Vec<[f32; 2]> = pose.joints_2d_px.iter().map(|p| p.to_array()).collect();
    let mut line = json!({
        "seq": pose.seq,
        "ts_capture_ns": pose.ts_capture_ns,
        "joints_in_cam_m": v3(&pose.joints_in_cam_m),
        "joints_in_head_m": v3(&pose.joints_in_head_m),
        "joints_2d_px": j2d.iter().map(|p| p.iter().map(|&v| if v.is_finite() { json!(v) } else { json!(null) }).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "betas": pose.betas,
        "pose_axis_angle": v3(&aa),
        "cam_t_m": pose.cam_t_m.to_array(),
        "in_view_fraction": pose.in_view_fraction,
        "in_view_mask": pose.in_view_mask,
        "confidence": pose.confidence,
        "latency_us": {"remap": t.remap_us, "infer": t.infer_us, "decode": t.decode_us, "total": t.total_us()},
    });
    if pose.root_relative {
        // No position: no cam_t_m, joints relative to the pelvis.
        if let Some(m) = line.as_object_mut() {
            m.remove("cam_t_m");
            m.insert("root_relative".into(), json!(true));
            m.insert("raw_rot_dev".into(), json!(pose.raw_rot_dev));
        }
    }
    if let Some(link_pose) = link {
        line["link_joints_in_head_m"] = json!(link_pose.joints_in_head_m);
        line["link_rotations_xyzw"] = json!(link_pose.rotations);
    }
    line
}

/// `--overlay`: the frame with the ground-truth (red) and predicted (green) skeletons.
fn write_overlay(
    dir: &std::path::Path,
    i: u32,
    layout: &f2m_runtime::frame::FrameLayout,
    payload: &[u8],
    ground_truth: Option<&f2m_runtime::recording::GroundTruth>,
    pose: &Pose,
    rgb: &mut [u8],
) -> Result<()> {
    to_rgb8(layout, payload, rgb).with_context(|| format!("frame {i}: converting to RGB"))?;
    let (w, h) = (layout.width_px as usize, layout.height_px as usize);
    let r = (w.min(h) as f32 / 160.0).max(1.0);
    let mut canvas = Canvas { width: w, height: h, data: rgb };
    if let Some(g) = ground_truth {
        canvas.skeleton(&g.joints_2d_px, g.in_image | g.visible, &SMPL_PARENTS, [220, 40, 40], [255, 90, 90], r);
    }
    let mut px = [[f32::NAN; 2]; 24];
    let mut mask = 0u32;
    for (j, p) in pose.joints_2d_px.iter().enumerate() {
        px[j] = p.to_array();
        if p.is_finite() {
            mask |= 1 << j;
        }
    }
    canvas.skeleton(&px, mask, &SMPL_PARENTS, [40, 220, 60], [150, 255, 150], r);
    let path = dir.join(format!("frame_{i:05}.png"));
    image::save_buffer(&path, rgb, w as u32, h as u32, image::ColorType::Rgb8)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The recording (at least one complete frame; a truncated tail is warned about) and the
/// pipeline for its stored calibration, announced on stdout.
fn open(a: &Args) -> Result<(Reader, u32, f2m_runtime::frame::FrameLayout, f2m_runtime::pipeline::Pipeline)> {
    let mut reader = Reader::open(&a.recording)
        .with_context(|| format!("opening the recording {}", a.recording.display()))?;
    let n_total = reader.frame_count();
    if n_total == 0 {
        bail!("{}: the recording holds no complete frame", a.recording.display());
    }
    if let Some(tail) = reader.report().truncated_tail.as_ref() {
        eprintln!("warning: {}: {tail}", a.recording.display());
    }
    let calib = session::recording_calibration(reader.calibration_toml(), &a.recording)?;
    let first = reader
        .read_meta(0)
        .with_context(|| format!("{}: reading frame 0", a.recording.display()))?;
    let layout = first.layout;
    let model = a.pipe.model();
    let body = a.pipe.decoder_body();
    let built = session::build_pipeline(
        &model,
        &body,
        a.pipe.tables.as_deref(),
        calib,
        &format!("{} (stored calibration)", a.recording.display()),
        layout,
        &a.pipe,
    )?;
    let pipeline = built.pipeline;
    let report = built.report;
    println!("{}", report.summary(&model));
    if let Some(w) = report.graph_from.warning() {
        eprintln!("warning: {w}");
    }
    if let Some(note) = a.pipe.model_note() {
        println!("  {note}");
    }
    Ok((reader, n_total, layout, pipeline))
}

/// What the replay counted.
#[derive(Default)]
struct Tally {
    corrupt: u32,
    failed: u32,
    done: u32,
    first_pose_ms: Option<f64>,
    sum_mpjpe: f64,
    sum_pa: f64,
    n_gt: u32,
    /// rotmat229 graphs: how far each frame's raw matrices were from rotations.
    rot_devs: Vec<f32>,
    root_relative: bool,
    gt_nonfinite: u64,
    osc_errors: u64,
}

/// The frame's ground-truth joints for the accuracy: `None` when absent or damaged
/// (named on stderr); moved to the pelvis when the pose is root-relative.
fn ground_truth_joints(
    ground_truth: Option<&f2m_runtime::recording::GroundTruth>,
    pose: &Pose,
    i: u32,
    bar: &indicatif::ProgressBar,
    tally: &mut Tally,
) -> Option<Vec<Vec3>> {
    let mut gt_joints: Option<Vec<Vec3>> = ground_truth
        .map(|g| g.joints_in_cam_m.iter().map(|j| Vec3::from_array(*j)).collect());
    // Damaged ground truth (NaN, infinite) is named and left out of the accuracy,
    // never averaged into a NaN.
    if let Some(j) = gt_joints.as_ref().and_then(|g| g.iter().position(|v| !v.is_finite())) {
        tally.gt_nonfinite += 1;
        if tally.gt_nonfinite <= 5 {
            warn_line(
                bar,
                format!("frame {i}: ground truth joints_in_cam_m[{j}] is not finite: expected metres; frame left out of the accuracy"),
            );
        }
        gt_joints = None;
    }
    if pose.root_relative {
        // No predicted position: compare with the ground truth moved to its pelvis.
        tally.root_relative = true;
        tally.rot_devs.push(pose.raw_rot_dev);
        if let Some(gt) = gt_joints.as_mut() {
            let root = gt.first().copied().unwrap_or(Vec3::ZERO);
            gt.iter_mut().for_each(|j| *j -= root);
        }
    }
    gt_joints
}

/// The end-of-run report: frames, cold start, stage latencies, rotmat229 deviations,
/// accuracy, the avatar link's counters.
fn print_summary(
    a: &Args,
    n: u32,
    tally: &Tally,
    hist: &[Histogram<u64>; 4],
    osc: Option<&f2m_runtime::link::osc::OscLink>,
) {
    let Tally { corrupt, failed, done, first_pose_ms, sum_mpjpe, sum_pa, n_gt, ref rot_devs, root_relative, gt_nonfinite, .. } =
        *tally;
    let mut rot_devs = rot_devs.clone();
    println!(
        "{done} frames replayed, {corrupt} corrupt skipped, {failed} failed, of {n} in {}",
        a.recording.display()
    );
    if let Some(ms) = first_pose_ms {
        println!("cold start to first pose: {ms:.0} ms");
    }
    if done > 0 {
        println!("latency (us)      p50      p90      p99      max");
        for (name, h) in ["remap", "infer", "decode", "total"].iter().zip(hist.iter()) {
            println!(
                "  {:<8} {:>9} {:>8} {:>8} {:>8}",
                name,
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.9),
                h.value_at_quantile(0.99),
                h.max()
            );
        }
    }
    if !rot_devs.is_empty() {
        rot_devs.sort_by(f32::total_cmp);
        let q = |f: f64| rot_devs[((rot_devs.len() - 1) as f64 * f).round() as usize];
        println!(
            "raw rotation matrices (rotmat229) -> nearest rotation, max |M - R|_F per frame: p50 {:.3}, max {:.3} (0 = orthonormal)",
            q(0.5),
            q(1.0)
        );
        println!("poses are root-relative (no position from this model): no cam_t_m, FLAG_ROOT_RELATIVE on the link");
    }
    if n_gt > 0 {
        println!(
            "accuracy over {n_gt} frames with ground truth{}: MPJPE {:.1} mm, PA-MPJPE {:.1} mm",
            if root_relative { " (MPJPE root-aligned)" } else { "" },
            sum_mpjpe / n_gt as f64 * 1e3,
            sum_pa / n_gt as f64 * 1e3
        );
    }
    if gt_nonfinite > 0 {
        println!("{gt_nonfinite} frames with non-finite ground truth left out of the accuracy");
    }
    if let Some(d) = &a.overlay {
        println!("overlays: {}", d.display());
    }
    if let Some(l) = osc {
        let s = l.stats();
        println!(
            "{} link: {} datagrams sent, {} dropped",
            l.protocol().name(),
            s.datagrams_sent,
            s.datagrams_dropped
        );
    }
}

pub fn run(a: Args) -> Result<()> {
    let t_start = Instant::now();
    let (mut reader, n_total, layout, mut pipeline) = open(&a)?;

    let mut out = match &a.out {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    if let Some(d) = &a.overlay {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }

    let mut osc = a.osc.open()?;
    let mut filter = match a.filter.params(osc.is_some())? {
        Some(p) => Some(f2m_runtime::filter::PoseFilter::new(p)?),
        None => None,
    };
    if let Some(l) = &osc {
        println!(
            "{} link to {}, filter {}",
            l.protocol().name(),
            l.peer(),
            if filter.is_some() { "on" } else { "off" }
        );
    }
    let mut tally = Tally::default();
    let mut first_ts_ns = None;
    let n = a.frames.map_or(n_total, |f| f.min(n_total));
    let bar = indicatif::ProgressBar::new(n as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {per_sec} eta {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut hist: [Histogram<u64>; 4] = [
        Histogram::new_with_bounds(1, 60_000_000, 3)?,
        Histogram::new_with_bounds(1, 60_000_000, 3)?,
        Histogram::new_with_bounds(1, 60_000_000, 3)?,
        Histogram::new_with_bounds(1, 60_000_000, 3)?,
    ];
    let mut buf = Vec::new();
    let mut rgb = vec![0u8; layout.rgb8_len()];
    let mut pose = Pose::default();

    for i in 0..n {
        bar.inc(1);
        let frame = match reader.read_frame(i, &mut buf) {
            Ok(f) => f,
            Err(e) if e.is_corrupt_frame() => {
                tally.corrupt += 1;
                warn_line(&bar, format!("frame {i}: skipped: {e}"));
                continue;
            }
            Err(e) => return Err(e).with_context(|| format!("{}: frame {i}", a.recording.display())),
        };
        let meta = frame.meta;
        if let Err(e) = pipeline.process(&meta.layout, frame.payload, meta.v4l2_sequence, meta.ts_capture_ns, &mut pose) {
            tally.failed += 1;
            warn_line(&bar, format!("frame {i}: skipped: {e}"));
            continue;
        }
        tally.done += 1;
        tally.first_pose_ms.get_or_insert(t_start.elapsed().as_secs_f64() * 1e3);
        let t = pose.times;
        for (h, v) in hist.iter_mut().zip([t.remap_us, t.infer_us, t.decode_us, t.total_us()]) {
            h.saturating_record(v.max(1.0) as u64);
        }
        let mut link_pose = pipeline.link_packet(&pose);
        if let Some(f) = filter.as_mut() {
            f.apply_link_pose(&mut link_pose);
        }
        if let Some(l) = osc.as_mut() {
            let t0 = *first_ts_ns.get_or_insert(pose.ts_capture_ns);
            let time_s = pose.ts_capture_ns.saturating_sub(t0) as f32 * 1e-9;
            if let Err(e) = l.send_pose(&link_pose, time_s) {
                tally.osc_errors += 1;
                if tally.osc_errors <= 5 {
                    warn_line(&bar, format!("frame {i}: {e}"));
                }
            }
        }
        let gt_joints = ground_truth_joints(frame.ground_truth.as_ref(), &pose, i, &bar, &mut tally);
        let mut err_line = String::new();
        if let Some(gt) = &gt_joints {
            let e = mpjpe(&pose.joints_in_cam_m, gt);
            let pa = pa_mpjpe(&pose.joints_in_cam_m, gt);
            tally.sum_mpjpe += e;
            tally.sum_pa += pa;
            tally.n_gt += 1;
            err_line = format!("  mpjpe {:5.1} mm  pa-mpjpe {:5.1} mm", e * 1e3, pa * 1e3);
        }
        if !a.quiet {
            out_line(&bar, status_line(&pose, &err_line));
        }
        if let Some(w) = out.as_mut() {
            let line = json_line(&pose, (osc.is_some() || filter.is_some()).then_some(&link_pose));
            writeln!(w, "{line}")?;
        }
        if let Some(dir) = &a.overlay {
            write_overlay(dir, i, &meta.layout, frame.payload, frame.ground_truth.as_ref(), &pose, &mut rgb)?;
        }
    }
    bar.finish_and_clear();
    if let Some(mut w) = out {
        w.flush()?;
    }

    print_summary(&a, n, &tally, &hist, osc.as_ref());
    if tally.done == 0 {
        bail!("no frame of {} could be processed", a.recording.display());
    }
    Ok(())
}
