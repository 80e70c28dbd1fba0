//! `f2m export bvh <replay.jsonl | recording.f2mrec> --out walk.bvh`: the poses as a BVH
//! motion capture file (Biovision Hierarchy, as Blender, MotionBuilder and Maya import it).
//!
//! - Skeleton: the 24 SMPL joints in SMPL's tree, named after SMPL; each joint's OFFSET
//!   is its offset from its parent in the shaped rest pose (`R_p^-1 (J_j - J_p)` from the
//!   poses, averaged over the frames: for SMPL this is the rest offset of the mean betas).
//!   The hand ends and the feet, head have an `End Site` half their own bone's length
//!   further on.
//! - Frame: the head frame (the mount's fixed frame: x to the wearer's left, y up, z
//!   forward; right-handed, Y up as BVH expects), metres.
//! - Motion: one line per pose, at the input's rate (`Frame Time` from the median step
//!   of `ts_capture_ns`, else `--fps`). The root (pelvis) has `Xposition Yposition
//!   Zposition Zrotation Xrotation Yrotation`, every other joint `Zrotation Xrotation
//!   Yrotation`, degrees, applied as `Rz * Rx * Ry` (the usual BVH order); joint 0 is the
//!   body's orientation in the head frame, the others SMPL's local rotations.
//! - From a replay's JSON lines (`f2m replay --out`): joints in the head frame and
//!   axis-angle rotations in the camera frame; the camera-to-head rotation is fitted from
//!   the lines' own `joints_in_cam_m` / `joints_in_head_m` (exact for a rigid mount; a
//!   residual over 0.1 mm is refused). From a recording: the pipeline runs
//!   (`--model`, `--body`, `--tables`), optionally with `--filter on`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use f2m_runtime::link::avatar::{SMPL_JOINT_NAMES, SMPL_PARENTS};
use f2m_runtime::pipeline::Pose;
use f2m_runtime::smpl::rotation::axis_angle_to_mat3;
use f2m_runtime::smpl::NUM_JOINTS;
use glam::{EulerRot, Mat3, Quat, Vec3};
use serde_json::Value;

use crate::session;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand)]
pub enum What {
    /// A BVH file of the poses (SMPL skeleton, head frame, metres).
    Bvh(BvhArgs),
}

#[derive(clap::Args)]
pub struct BvhArgs {
    /// `f2m replay --out` JSON lines, or a recording (`.f2mrec`) to run the pipeline on.
    pub input: PathBuf,
    /// The BVH file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Bone offsets: `mean` (a fixed skeleton: each OFFSET the mean over the frames, what
    /// animation tools expect; the poses' own offsets differ from it as the predicted
    /// body shape varies, by as much as the command prints) or `per-frame` (every joint
    /// also gets position channels carrying each frame's own offset, so the file's joints
    /// are the poses' joints exactly).
    #[arg(long, value_enum, default_value_t = Offsets::Mean)]
    pub offsets: Offsets,
    /// Frame rate when the input has no usable `ts_capture_ns`.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    #[command(flatten)]
    pub pipe: session::PipelineArgs,
    #[command(flatten)]
    pub filter: session::FilterArgs,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Offsets {
    Mean,
    PerFrame,
}

/// One pose in the head frame.
struct Frame {
    ts_ns: Option<u64>,
    joints_m: [Vec3; NUM_JOINTS],
    /// Joint 0 global in the head frame; the others relative to the parent.
    local: [Quat; NUM_JOINTS],
}

pub fn run(a: Args) -> Result<()> {
    match a.what {
        What::Bvh(b) => run_bvh(b),
    }
}

fn parent(j: usize) -> Option<usize> {
    SMPL_PARENTS.get(j).map(|&p| p as usize).filter(|&p| p < NUM_JOINTS)
}

fn run_bvh(a: BvhArgs) -> Result<()> {
    if !(a.fps.is_finite() && a.fps > 0.0) {
        bail!("--fps {}: expected a positive frame rate", a.fps);
    }
    let is_rec = a.input.extension().is_some_and(|e| e == "f2mrec");
    let frames = if is_rec { from_recording(&a)? } else { from_jsonl(&a.input)? };
    if frames.is_empty() {
        bail!("{}: no pose to export", a.input.display());
    }
    // Offsets: R_p^-1 (J_j - J_p) per frame, averaged.
    let mut offsets = [Vec3::ZERO; NUM_JOINTS];
    let mut per_frame = Vec::with_capacity(frames.len());
    for f in &frames {
        let mut global = [Quat::IDENTITY; NUM_JOINTS];
        let mut off = [Vec3::ZERO; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            match parent(j) {
                Some(p) => {
                    global[j] = global[p] * f.local[j];
                    off[j] = global[p].inverse() * (f.joints_m[j] - f.joints_m[p]);
                }
                None => global[j] = f.local[j],
            }
        }
        for (o, x) in offsets.iter_mut().zip(off.iter()) {
            *o += *x / frames.len() as f32;
        }
        per_frame.push(off);
    }
    let spread_mm = per_frame
        .iter()
        .flat_map(|off| off.iter().zip(offsets.iter()).map(|(a, b)| (*a - *b).length()))
        .fold(0.0f32, f32::max)
        * 1e3;
    let frame_time_s = frame_time(&frames).unwrap_or(1.0 / a.fps);
    let per_frame = (a.offsets == Offsets::PerFrame).then_some(&per_frame[..]);
    let text = bvh_text(&frames, &offsets, per_frame, frame_time_s);
    std::fs::write(&a.out, text).with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "{}: {} frames at {:.3} fps, SMPL skeleton (24 joints, head frame, metres); OFFSETs: the mean of the frames' offsets, which differ from it by at most {:.2} mm{}",
        a.out.display(),
        frames.len(),
        1.0 / frame_time_s,
        spread_mm,
        if per_frame.is_some() { " (carried per frame by position channels)" } else { "" }
    );
    Ok(())
}

/// Median step of the timestamps, seconds; `None` when there is none usable.
fn frame_time(frames: &[Frame]) -> Option<f64> {
    let mut steps: Vec<u64> = frames
        .windows(2)
        .filter_map(|w| Some(w[1].ts_ns?.checked_sub(w[0].ts_ns?)).flatten())
        .filter(|&d| d > 0)
        .collect();
    if steps.is_empty() {
        return None;
    }
    steps.sort_unstable();
    Some(steps[steps.len() / 2] as f64 * 1e-9)
}

/// The joints in the order the hierarchy lists them (depth first), which is the order of
/// the motion's channels.
fn hierarchy_order() -> Vec<usize> {
    fn visit(j: usize, out: &mut Vec<usize>) {
        out.push(j);
        for c in (0..NUM_JOINTS).filter(|&c| parent(c) == Some(j)) {
            visit(c, out);
        }
    }
    let mut out = Vec::with_capacity(NUM_JOINTS);
    visit(0, &mut out);
    out
}

fn bvh_text(frames: &[Frame], offsets: &[Vec3; NUM_JOINTS], per_frame: Option<&[[Vec3; NUM_JOINTS]]>, frame_time_s: f64) -> String {
    let mut s = String::from("HIERARCHY\n");
    write_joint(&mut s, 0, 0, offsets, per_frame.is_some());
    let _ = writeln!(s, "MOTION\nFrames: {}\nFrame Time: {:.9}", frames.len(), frame_time_s);
    let order = hierarchy_order();
    for (i, f) in frames.iter().enumerate() {
        let mut line = String::new();
        for (k, &j) in order.iter().enumerate() {
            let sep = if k == 0 { "" } else { " " };
            if j == 0 {
                let p = f.joints_m[0];
                let _ = write!(line, "{:.6} {:.6} {:.6}", p.x, p.y, p.z);
            } else if let Some(off) = per_frame.and_then(|o| o.get(i)) {
                let p = off[j];
                let _ = write!(line, "{sep}{:.6} {:.6} {:.6}", p.x, p.y, p.z);
            }
            let (z, x, y) = f.local[j].to_euler(EulerRot::ZXY);
            let _ = write!(line, " {:.6} {:.6} {:.6}", z.to_degrees(), x.to_degrees(), y.to_degrees());
        }
        s.push_str(&line);
        s.push('\n');
    }
    s
}

fn write_joint(s: &mut String, j: usize, depth: usize, offsets: &[Vec3; NUM_JOINTS], positions: bool) {
    let pad = "\t".repeat(depth);
    let o = if j == 0 { Vec3::ZERO } else { offsets[j] };
    let kind = if j == 0 { "ROOT" } else { "JOINT" };
    let _ = writeln!(s, "{pad}{kind} {}\n{pad}{{", SMPL_JOINT_NAMES[j]);
    let _ = writeln!(s, "{pad}\tOFFSET {:.6} {:.6} {:.6}", o.x, o.y, o.z);
    if j == 0 || positions {
        let _ = writeln!(s, "{pad}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation");
    } else {
        let _ = writeln!(s, "{pad}\tCHANNELS 3 Zrotation Xrotation Yrotation");
    }
    let children: Vec<usize> = (0..NUM_JOINTS).filter(|&c| parent(c) == Some(j)).collect();
    if children.is_empty() {
        let e = offsets[j] * 0.5;
        let _ = writeln!(s, "{pad}\tEnd Site\n{pad}\t{{\n{pad}\t\tOFFSET {:.6} {:.6} {:.6}\n{pad}\t}}", e.x, e.y, e.z);
    }
    for c in children {
        write_joint(s, c, depth + 1, offsets, positions);
    }
    let _ = writeln!(s, "{pad}}}");
}

fn from_recording(a: &BvhArgs) -> Result<Vec<Frame>> {
    let rec = &a.input;
    let (mut reader, built) = session::open_recording_pipeline(rec, &a.pipe, &a.pipe.decoder_body())?;
    let n = reader.frame_count();
    let mut pipeline = built.pipeline;
    let mut filter = match a.filter.params(false)? {
        Some(p) => Some(f2m_runtime::filter::PoseFilter::new(p)?),
        None => None,
    };
    let (mut buf, mut pose, mut out) = (Vec::new(), Pose::default(), Vec::new());
    for i in 0..n {
        let frame = match reader.read_frame(i, &mut buf) {
            Ok(f) => f,
            Err(e) if e.is_corrupt_frame() => {
                eprintln!("frame {i}: skipped: {e}");
                continue;
            }
            Err(e) => return Err(e).with_context(|| format!("{}: frame {i}", rec.display())),
        };
        let meta = frame.meta;
        if let Err(e) = pipeline.process(&meta.layout, frame.payload, meta.v4l2_sequence, meta.ts_capture_ns, &mut pose) {
            eprintln!("frame {i}: skipped: {e}");
            continue;
        }
        let mut p = pipeline.link_packet(&pose);
        if let Some(f) = filter.as_mut() {
            f.apply_link_pose(&mut p);
        }
        let rot = p.rotations.unwrap_or([[0.0, 0.0, 0.0, 1.0]; NUM_JOINTS]);
        out.push(Frame {
            ts_ns: Some(meta.ts_capture_ns),
            joints_m: p.joints_in_head_m.map(Vec3::from_array),
            local: rot.map(|q| Quat::from_array(q).normalize()),
        });
    }
    Ok(out)
}

fn rows3(v: Option<&Value>, at: &str, key: &str) -> Result<[Vec3; NUM_JOINTS]> {
    let arr = v
        .and_then(Value::as_array)
        .filter(|a| a.len() == NUM_JOINTS)
        .with_context(|| format!("{at}: `{key}`: expected {NUM_JOINTS} rows of 3 numbers"))?;
    let mut out = [Vec3::ZERO; NUM_JOINTS];
    for (j, (o, r)) in out.iter_mut().zip(arr).enumerate() {
        let r = r.as_array().filter(|r| r.len() == 3).with_context(|| format!("{at}: `{key}`[{j}]: expected 3 numbers"))?;
        let mut c = [0.0f32; 3];
        for (k, x) in r.iter().enumerate() {
            c[k] = x.as_f64().with_context(|| format!("{at}: `{key}`[{j}]: expected numbers, found {x}"))? as f32;
        }
        *o = Vec3::from_array(c);
    }
    Ok(out)
}

/// The rotation `R` with `head - head[0] = R (cam - cam[0])` for all joints (least
/// squares, then the nearest rotation), and its largest residual in metres.
fn fit_head_from_cam(cam: &[Vec3; NUM_JOINTS], head: &[Vec3; NUM_JOINTS]) -> (Mat3, f32) {
    let (mut m, mut nn) = (Mat3::ZERO, Mat3::ZERO);
    for j in 1..NUM_JOINTS {
        let (a, b) = (cam[j] - cam[0], head[j] - head[0]);
        m += Mat3::from_cols(b * a.x, b * a.y, b * a.z);
        nn += Mat3::from_cols(a * a.x, a * a.y, a * a.z);
    }
    let r = Mat3::from_quat(Quat::from_mat3(&(m * nn.inverse())).normalize());
    let resid = (1..NUM_JOINTS)
        .map(|j| (r * (cam[j] - cam[0]) - (head[j] - head[0])).length())
        .fold(0.0f32, f32::max);
    (r, resid)
}

fn from_jsonl(path: &Path) -> Result<Vec<Frame>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (ln, raw) in text.lines().enumerate() {
        if raw.trim().is_empty() {
            continue;
        }
        let at = format!("{}:{}", path.display(), ln + 1);
        let v: Value = serde_json::from_str(raw).with_context(|| format!("{at}: not JSON"))?;
        let cam = rows3(v.get("joints_in_cam_m"), &at, "joints_in_cam_m")?;
        let head = rows3(v.get("joints_in_head_m"), &at, "joints_in_head_m")?;
        let aa = rows3(v.get("pose_axis_angle"), &at, "pose_axis_angle")?;
        let (head_from_cam, resid) = fit_head_from_cam(&cam, &head);
        if !(resid < 1e-4) {
            bail!("{at}: `joints_in_head_m` is not a rigid motion of `joints_in_cam_m` (residual {:.3} mm, expected < 0.1 mm)", resid * 1e3);
        }
        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        for (j, (q, r)) in local.iter_mut().zip(aa.iter()).enumerate() {
            let m = axis_angle_to_mat3(*r).with_context(|| format!("{at}: `pose_axis_angle`[{j}]: expected a finite axis-angle"))?;
            let m = if j == 0 { head_from_cam * m } else { m };
            *q = Quat::from_mat3(&m).normalize();
        }
        out.push(Frame { ts_ns: v.get("ts_capture_ns").and_then(Value::as_u64), joints_m: head, local });
    }
    Ok(out)
}
