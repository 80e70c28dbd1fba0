//! `f2m eval`: accuracy of predicted SMPL bodies against ground truth.
//!
//! Two inputs:
//! - `f2m eval <recording>`: runs the device pipeline on every frame that has ground truth.
//! - `f2m eval --pred pred.jsonl --gt gt.jsonl`: `pred.jsonl` as `f2m replay --out` writes
//!   it (`seq`, `joints_in_cam_m`, `betas`, `pose_axis_angle`, `cam_t_m`; `transl_m` is
//!   accepted in place of `cam_t_m`, so a `gt.jsonl` can be its own prediction), `gt.jsonl`
//!   as `f2m recording export` writes it (`seq`, `joints_in_cam_m`, `betas`,
//!   `pose_axis_angle`, `transl_m`, optional `in_image`). Lines are matched by `seq`;
//!   lines without a match are counted and left out.
//!
//! Metrics, in millimetres, means over frames of per-frame means:
//! - MPJPE / PA-MPJPE over the 24 SMPL joints in the camera frame (PA: per-frame
//!   similarity alignment with scale and the reflection fix, `f2m_runtime::metrics`).
//! - MPVPE / PA-MPVPE over the body model's vertices, both bodies skinned with the same
//!   body model (`--body`) from their betas, rotations and translation.
//! - Per joint (SMPL joint names): mean error and mean PA error (alignment over all 24).
//! - Split by visibility: joint errors averaged over the (frame, joint) pairs inside vs.
//!   outside the lens field of view. The mask is the ground truth's `in_image` (from the
//!   recording; for `gt.jsonl` recomputed by projecting `joints_in_cam_m` through
//!   `--calib` when given, else the line's `in_image`; without either there is no split).
//! - Jitter: the mean joint acceleration magnitude `|x[t+1] - 2 x[t] + x[t-1]|` in
//!   mm/frame^2 over the 24 joints and every three consecutive frames (by `seq`), of the
//!   prediction and, for reference, of the ground truth. With `--filter on` the same
//!   MPJPE, PA-MPJPE and jitter again for the prediction smoothed by the One Euro filter
//!   (`f2m_runtime::filter`; time from `ts_capture_ns`, else `seq / --fps`). The filter
//!   is off unless asked.
//! - Confidence: when the poses carry one (a graph with `joints_aux`), the Spearman rank
//!   correlation between the per-frame confidence and the per-frame MPJPE (negative:
//!   higher confidence, lower error).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use f2m_runtime::lens::{file::parse_toml, Calibration};
use f2m_runtime::metrics::{mpjpe, pa_errors, pa_mpjpe};
use f2m_runtime::pipeline::Pose;
use f2m_runtime::smpl::rotation::axis_angle_to_mat3;
use f2m_runtime::smpl::{BodyModel, NUM_BETAS, NUM_JOINTS, SMPL_JOINT_NAMES};
use glam::{Mat3, Vec3};
use serde_json::{json, Map, Value};

use crate::session;


#[derive(clap::Args)]
pub struct Args {
    /// A recording (`.f2mrec`) with ground truth; the pipeline runs on it.
    pub recording: Option<PathBuf>,
    /// Predictions (`f2m replay --out` JSON lines), with `--gt`.
    #[arg(long, requires = "gt", conflicts_with = "recording")]
    pub pred: Option<PathBuf>,
    /// Ground truth (`f2m recording export`'s `gt.jsonl`), with `--pred`.
    #[arg(long, requires = "pred")]
    pub gt: Option<PathBuf>,
    /// Lens calibration (TOML) for the visibility split of `--gt` (e.g. the export's
    /// `calibration.toml`); default: the lines' `in_image`.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    #[command(flatten)]
    pub pipe: session::PipelineArgs,
    /// Write the metrics as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub filter: session::FilterArgs,
    /// Frame rate for the filter's time step when prediction lines have no
    /// `ts_capture_ns`.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
}

/// One evaluated frame, in order, for jitter, filtering and confidence.
#[derive(Clone, Debug)]
struct TrackFrame {
    seq: u64,
    ts_ns: u64,
    pred: [Vec3; NUM_JOINTS],
    gt: [Vec3; NUM_JOINTS],
    confidence: Option<f32>,
}

/// Mean joint acceleration, mm/frame^2, over triples of consecutive `seq`s; `None`
/// without any.
fn jitter_mm(track: &[TrackFrame], pick: impl Fn(&TrackFrame) -> &[Vec3; NUM_JOINTS]) -> Option<f64> {
    let (mut sum, mut n) = (0.0f64, 0u64);
    for w in track.windows(3) {
        if w[1].seq != w[0].seq + 1 || w[2].seq != w[1].seq + 1 {
            continue;
        }
        let (a, b, c) = (pick(&w[0]), pick(&w[1]), pick(&w[2]));
        for j in 0..NUM_JOINTS {
            sum += (c[j].as_dvec3() - 2.0 * b[j].as_dvec3() + a[j].as_dvec3()).length();
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64 * 1e3)
}

/// Ranks with ties averaged (1-based).
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut out = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut k = i;
        while k + 1 < idx.len() && v[idx[k + 1]] == v[idx[i]] {
            k += 1;
        }
        let r = (i + k) as f64 / 2.0 + 1.0;
        for &ix in &idx[i..=k] {
            out[ix] = r;
        }
        i = k + 1;
    }
    out
}

/// Spearman's rank correlation (Pearson on the ranks); `None` for fewer than 3 pairs or
/// a constant side.
fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() < 3 || x.len() != y.len() {
        return None;
    }
    let (rx, ry) = (ranks(x), ranks(y));
    let n = rx.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in rx.iter().zip(&ry) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// One body: joints as given, and the parameters to skin it.
#[derive(Clone, Debug)]
pub struct Body {
    pub joints_in_cam_m: [Vec3; NUM_JOINTS],
    pub betas: [f32; NUM_BETAS],
    pub rotations: [Mat3; NUM_JOINTS],
    pub transl_m: Vec3,
}

/// Running sums of every metric.
struct Acc {
    frames: u32,
    sum_mpjpe: f64,
    sum_pa_mpjpe: f64,
    sum_mpvpe: f64,
    sum_pa_mpvpe: f64,
    joint_sum: [f64; NUM_JOINTS],
    joint_pa_sum: [f64; NUM_JOINTS],
    /// [in view, out of view]: (sum error, sum PA error, count).
    vis: [(f64, f64, u64); 2],
    has_mask: bool,
    body: BodyModel,
    verts_pred: Vec<Vec3>,
    verts_gt: Vec<Vec3>,
    track: Vec<TrackFrame>,
}

impl Acc {
    fn new(body: BodyModel) -> Acc {
        let v = body.num_vertices();
        Acc {
            frames: 0,
            sum_mpjpe: 0.0,
            sum_pa_mpjpe: 0.0,
            sum_mpvpe: 0.0,
            sum_pa_mpvpe: 0.0,
            joint_sum: [0.0; NUM_JOINTS],
            joint_pa_sum: [0.0; NUM_JOINTS],
            vis: [(0.0, 0.0, 0); 2],
            has_mask: false,
            body,
            verts_pred: vec![Vec3::ZERO; v],
            verts_gt: vec![Vec3::ZERO; v],
            track: Vec::new(),
        }
    }

    fn add(&mut self, pred: &Body, gt: &Body, in_view: Option<u32>, at: &str) -> Result<()> {
        let (p, g) = (&pred.joints_in_cam_m[..], &gt.joints_in_cam_m[..]);
        self.sum_mpjpe += mpjpe(p, g);
        self.sum_pa_mpjpe += pa_mpjpe(p, g);
        let mut pa = [0.0f64; NUM_JOINTS];
        pa_errors(p, g, &mut pa);
        let mut skinned = [Vec3::ZERO; NUM_JOINTS];
        self.body
            .skin(&pred.betas, &pred.rotations, pred.transl_m, &mut self.verts_pred, &mut skinned)
            .with_context(|| format!("{at}: skinning the prediction"))?;
        self.body
            .skin(&gt.betas, &gt.rotations, gt.transl_m, &mut self.verts_gt, &mut skinned)
            .with_context(|| format!("{at}: skinning the ground truth"))?;
        self.sum_mpvpe += mpjpe(&self.verts_pred, &self.verts_gt);
        self.sum_pa_mpvpe += pa_mpjpe(&self.verts_pred, &self.verts_gt);
        for j in 0..NUM_JOINTS {
            let e = (p[j].as_dvec3() - g[j].as_dvec3()).length();
            self.joint_sum[j] += e;
            self.joint_pa_sum[j] += pa[j];
            if let Some(mask) = in_view {
                let k = usize::from(mask & (1 << j) == 0);
                self.vis[k].0 += e;
                self.vis[k].1 += pa[j];
                self.vis[k].2 += 1;
            }
        }
        self.has_mask |= in_view.is_some();
        self.frames += 1;
        Ok(())
    }
}

fn mm(sum: f64, n: f64) -> Value {
    let v = sum / n * 1e3;
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

pub fn run(a: Args) -> Result<()> {
    let body_path = a.pipe.body();
    let body = BodyModel::load(&body_path).with_context(|| format!("loading the body model {}", body_path.display()))?;
    let mut acc = Acc::new(body);
    let mut notes: Vec<String> = Vec::new();
    let source;
    let visibility_source;
    match (&a.recording, &a.pred, &a.gt) {
        (Some(rec), None, None) => {
            source = rec.display().to_string();
            visibility_source = "recording in_image".to_string();
            eval_recording(&a, rec, &body_path, &mut acc, &mut notes)?;
        }
        (None, Some(pred), Some(gt)) => {
            source = format!("{} vs {}", pred.display(), gt.display());
            let calib = match &a.calib {
                Some(c) => {
                    let text = std::fs::read_to_string(c).with_context(|| format!("reading {}", c.display()))?;
                    let name = c.display().to_string();
                    Some(parse_toml(&text, &name, c.parent()).with_context(|| format!("{name}: cannot parse"))?)
                }
                None => None,
            };
            visibility_source = match &a.calib {
                Some(c) => format!("projected through {}", c.display()),
                None => "gt.jsonl in_image".to_string(),
            };
            eval_jsonl(pred, gt, calib.as_ref(), a.fps, &mut acc, &mut notes)?;
        }
        _ => bail!("give a recording, or --pred <pred.jsonl> and --gt <gt.jsonl>"),
    }
    for n in &notes {
        eprintln!("note: {n}");
    }
    if acc.frames == 0 {
        bail!("{source}: no frame with both a prediction and ground truth");
    }
    let nf = f64::from(acc.frames);
    println!("{} frames evaluated ({source})", acc.frames);
    println!("  MPJPE    {:8.2} mm   PA-MPJPE {:8.2} mm", acc.sum_mpjpe / nf * 1e3, acc.sum_pa_mpjpe / nf * 1e3);
    println!("  MPVPE    {:8.2} mm   PA-MPVPE {:8.2} mm", acc.sum_mpvpe / nf * 1e3, acc.sum_pa_mpvpe / nf * 1e3);
    println!("  {:<15} {:>10} {:>10}", "joint (mm)", "MPJPE", "PA-MPJPE");
    let mut per_joint = Map::new();
    for (j, name) in SMPL_JOINT_NAMES.iter().enumerate() {
        println!("  {:<15} {:>10.2} {:>10.2}", name, acc.joint_sum[j] / nf * 1e3, acc.joint_pa_sum[j] / nf * 1e3);
        per_joint.insert(name.to_string(), json!({"mpjpe_mm": mm(acc.joint_sum[j], nf), "pa_mpjpe_mm": mm(acc.joint_pa_sum[j], nf)}));
    }
    let mut vis = Map::new();
    if acc.has_mask {
        for (k, label) in ["in_view", "out_of_view"].iter().enumerate() {
            let (e, pa, c) = acc.vis[k];
            let n = c as f64;
            if c > 0 {
                println!("  {:<15} {:>10.2} {:>10.2}   ({} joint-frames)", label, e / n * 1e3, pa / n * 1e3, c);
            } else {
                println!("  {:<15} {:>10} {:>10}   (0 joint-frames)", label, "-", "-");
            }
            vis.insert(label.to_string(), json!({"mpjpe_mm": mm(e, n), "pa_mpjpe_mm": mm(pa, n), "joint_frames": c}));
        }
        println!("  (visibility: {visibility_source})");
    } else {
        println!("  no visibility mask (give --calib, or a gt.jsonl with in_image)");
    }
    acc.track.sort_by_key(|f| f.seq);
    let jitter_pred = jitter_mm(&acc.track, |f| &f.pred);
    let jitter_gt = jitter_mm(&acc.track, |f| &f.gt);
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    println!("  jitter (mean joint acceleration, mm/frame^2): prediction {}, ground truth {}", fmt(jitter_pred), fmt(jitter_gt));
    let mut filtered = Value::Null;
    if let Some(params) = a.filter.params(false)? {
        let mut f = f2m_runtime::filter::PoseFilter::new(params)?;
        let mut smooth = acc.track.clone();
        let (mut sum, mut sum_pa) = (0.0f64, 0.0f64);
        for fr in smooth.iter_mut() {
            let mut j = fr.pred.map(|v| v.to_array());
            f.apply(fr.ts_ns, &mut j, None);
            fr.pred = j.map(Vec3::from_array);
            sum += mpjpe(&fr.pred, &fr.gt);
            sum_pa += pa_mpjpe(&fr.pred, &fr.gt);
        }
        let ns = smooth.len().max(1) as f64;
        let jf = jitter_mm(&smooth, |f| &f.pred);
        println!(
            "  filtered (One Euro: joints min_cutoff {} Hz beta {}, d_cutoff {} Hz): MPJPE {:8.2} mm   PA-MPJPE {:8.2} mm   jitter {} mm/frame^2",
            params.joints.min_cutoff_hz, params.joints.beta, params.joints.d_cutoff_hz,
            sum / ns * 1e3, sum_pa / ns * 1e3, fmt(jf)
        );
        filtered = json!({
            "mpjpe_mm": mm(sum, ns), "pa_mpjpe_mm": mm(sum_pa, ns), "jitter_mm_per_frame2": jf,
            "params": {"joints_min_cutoff_hz": params.joints.min_cutoff_hz, "joints_beta": params.joints.beta,
                       "rotations_min_cutoff_hz": params.rotations.min_cutoff_hz, "rotations_beta": params.rotations.beta,
                       "d_cutoff_hz": params.joints.d_cutoff_hz},
        });
    }
    let conf: Vec<(f64, f64)> = acc
        .track
        .iter()
        .filter_map(|f| f.confidence.map(|c| (f64::from(c), mpjpe(&f.pred, &f.gt))))
        .collect();
    let rho = if conf.len() == acc.track.len() {
        let (c, e): (Vec<f64>, Vec<f64>) = conf.into_iter().unzip();
        spearman(&c, &e)
    } else {
        None
    };
    match rho {
        Some(r) => println!("  confidence vs MPJPE: Spearman {r:+.3} over {} frames", acc.track.len()),
        None => println!("  confidence: unknown (the graph has no `joints_aux` output), no correlation"),
    }
    if let Some(p) = &a.json {
        let root = json!({
            "jitter_mm_per_frame2": jitter_pred,
            "gt_jitter_mm_per_frame2": jitter_gt,
            "filtered": filtered,
            "confidence_spearman_vs_mpjpe": rho,
            "source": source,
            "frames": acc.frames,
            "mpjpe_mm": mm(acc.sum_mpjpe, nf),
            "pa_mpjpe_mm": mm(acc.sum_pa_mpjpe, nf),
            "mpvpe_mm": mm(acc.sum_mpvpe, nf),
            "pa_mpvpe_mm": mm(acc.sum_pa_mpvpe, nf),
            "per_joint": per_joint,
            "visibility": if acc.has_mask { Value::Object(vis) } else { Value::Null },
            "visibility_source": if acc.has_mask { json!(visibility_source) } else { Value::Null },
            "notes": notes,
        });
        std::fs::write(p, serde_json::to_string_pretty(&root)?).with_context(|| format!("writing {}", p.display()))?;
        println!("json: {}", p.display());
    }
    Ok(())
}

fn eval_recording(a: &Args, rec: &Path, body_path: &Path, acc: &mut Acc, notes: &mut Vec<String>) -> Result<()> {
    let (mut reader, built) = session::open_recording_pipeline(rec, &a.pipe, body_path)?;
    let n = reader.frame_count();
    let model = a.pipe.model();
    let mut pipeline = built.pipeline;
    println!("model {} ({}), tables: {}", model.display(), built.report.meta_variant, built.report.tables_from);
    let mut buf = Vec::new();
    let mut pose = Pose::default();
    let (mut corrupt, mut failed, mut no_gt) = (0u32, 0u32, 0u32);
    for i in 0..n {
        let frame = match reader.read_frame(i, &mut buf) {
            Ok(f) => f,
            Err(e) if e.is_corrupt_frame() => {
                corrupt += 1;
                continue;
            }
            Err(e) => return Err(e).with_context(|| format!("{}: frame {i}", rec.display())),
        };
        let Some(g) = frame.ground_truth else {
            no_gt += 1;
            continue;
        };
        let meta = frame.meta;
        if let Err(e) = pipeline.process(&meta.layout, frame.payload, meta.v4l2_sequence, meta.ts_capture_ns, &mut pose) {
            failed += 1;
            eprintln!("frame {i}: skipped: {e}");
            continue;
        }
        let at = format!("{}: frame {i}", rec.display());
        let gt = Body {
            joints_in_cam_m: g.joints_in_cam_m.map(Vec3::from_array),
            betas: g.betas,
            rotations: rotations_of(&g.pose_axis_angle, &at, "pose_axis_angle")?,
            transl_m: Vec3::from_array(g.transl_m),
        };
        let pred = Body { joints_in_cam_m: pose.joints_in_cam_m, betas: pose.betas, rotations: pose.rotations, transl_m: pose.cam_t_m };
        acc.add(&pred, &gt, Some(g.in_image), &at)?;
        acc.track.push(TrackFrame {
            seq: u64::from(meta.v4l2_sequence),
            ts_ns: meta.ts_capture_ns,
            pred: pose.joints_in_cam_m,
            gt: gt.joints_in_cam_m,
            confidence: pose.confidence,
        });
    }
    for (count, what) in [(corrupt, "corrupt frames skipped"), (failed, "frames the pipeline failed on"), (no_gt, "frames without ground truth")] {
        if count > 0 {
            notes.push(format!("{}: {count} {what}", rec.display()));
        }
    }
    Ok(())
}

fn rotations_of(aa: &[[f32; 3]; NUM_JOINTS], at: &str, field: &str) -> Result<[Mat3; NUM_JOINTS]> {
    let mut out = [Mat3::IDENTITY; NUM_JOINTS];
    for (j, (o, r)) in out.iter_mut().zip(aa.iter()).enumerate() {
        *o = axis_angle_to_mat3(Vec3::from_array(*r)).with_context(|| format!("{at}: `{field}`[{j}]: expected a finite axis-angle"))?;
    }
    Ok(out)
}

/// One parsed JSON line: its body and `in_image` when present.
struct Line {
    body: Body,
    in_image: Option<u32>,
    ts_capture_ns: Option<u64>,
    confidence: Option<f32>,
}

fn floats<const N: usize>(v: &Value, at: &str, key: &str) -> Result<[f32; N]> {
    let arr = v.as_array().with_context(|| format!("{at}: `{key}`: expected an array of {N} numbers"))?;
    if arr.len() != N {
        bail!("{at}: `{key}`: expected {N} numbers, found {}", arr.len());
    }
    let mut out = [0.0f32; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = x.as_f64().with_context(|| format!("{at}: `{key}`: expected numbers, found {x}"))? as f32;
    }
    Ok(out)
}

fn rows3(v: &Value, at: &str, key: &str) -> Result<[[f32; 3]; NUM_JOINTS]> {
    let arr = v.as_array().with_context(|| format!("{at}: `{key}`: expected {NUM_JOINTS} rows of 3 numbers"))?;
    if arr.len() != NUM_JOINTS {
        bail!("{at}: `{key}`: expected {NUM_JOINTS} rows, found {}", arr.len());
    }
    let mut out = [[0.0f32; 3]; NUM_JOINTS];
    for (j, (o, r)) in out.iter_mut().zip(arr).enumerate() {
        *o = floats::<3>(r, at, &format!("{key}[{j}]"))?;
    }
    Ok(out)
}

fn get<'v>(m: &'v Map<String, Value>, key: &str, at: &str) -> Result<&'v Value> {
    m.get(key).with_context(|| format!("{at}: missing field `{key}`"))
}

/// Reads a JSON-lines file into `seq -> line`; lines without `joints_in_cam_m` (frames
/// without ground truth) are counted in the second value.
fn read_jsonl(path: &Path, transl_keys: &[&str]) -> Result<(HashMap<u64, Line>, u32)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = HashMap::new();
    let mut without = 0u32;
    for (ln, raw) in text.lines().enumerate() {
        if raw.trim().is_empty() {
            continue;
        }
        let at = format!("{}:{}", path.display(), ln + 1);
        let v: Value = serde_json::from_str(raw).with_context(|| format!("{at}: not JSON"))?;
        let m = v.as_object().with_context(|| format!("{at}: expected a JSON object"))?;
        let seq = get(m, "seq", &at)?.as_u64().with_context(|| format!("{at}: `seq`: expected an unsigned integer"))?;
        if !m.contains_key("joints_in_cam_m") {
            without += 1;
            continue;
        }
        let joints = rows3(get(m, "joints_in_cam_m", &at)?, &at, "joints_in_cam_m")?;
        let betas = floats::<NUM_BETAS>(get(m, "betas", &at)?, &at, "betas")?;
        let aa = rows3(get(m, "pose_axis_angle", &at)?, &at, "pose_axis_angle")?;
        let key = transl_keys
            .iter()
            .find(|k| m.contains_key(**k))
            .with_context(|| format!("{at}: missing field `{}`", transl_keys.join("` or `")))?;
        let transl = floats::<3>(get(m, key, &at)?, &at, key)?;
        let in_image = m.get("in_image").and_then(Value::as_u64).map(|x| x as u32);
        let body = Body {
            joints_in_cam_m: joints.map(Vec3::from_array),
            betas,
            rotations: rotations_of(&aa, &at, "pose_axis_angle")?,
            transl_m: Vec3::from_array(transl),
        };
        let ts_capture_ns = m.get("ts_capture_ns").and_then(Value::as_u64);
        let confidence = m.get("confidence").and_then(Value::as_f64).map(|c| c as f32);
        if out.insert(seq, Line { body, in_image, ts_capture_ns, confidence }).is_some() {
            bail!("{at}: `seq` {seq} appears twice; lines are matched by seq");
        }
    }
    Ok((out, without))
}

/// Bit `j` set when joint `j` projects through the lens inside the image.
fn in_image_mask(calib: &Calibration, joints_in_cam_m: &[Vec3; NUM_JOINTS]) -> u32 {
    let (w, h) = (calib.width_px as f32, calib.height_px as f32);
    let mut mask = 0;
    for (j, p) in joints_in_cam_m.iter().enumerate() {
        if let Some(px) = calib.lens.project(*p) {
            if px.x >= 0.0 && px.y >= 0.0 && px.x < w && px.y < h {
                mask |= 1 << j;
            }
        }
    }
    mask
}

fn eval_jsonl(pred: &Path, gt: &Path, calib: Option<&Calibration>, fps: f64, acc: &mut Acc, notes: &mut Vec<String>) -> Result<()> {
    if !(fps.is_finite() && fps > 0.0) {
        bail!("--fps {fps}: expected a positive frame rate");
    }
    let (preds, pred_without) = read_jsonl(pred, &["cam_t_m", "transl_m"])?;
    let (gts, gt_without) = read_jsonl(gt, &["transl_m"])?;
    let mut seqs: Vec<u64> = gts.keys().copied().collect();
    seqs.sort_unstable();
    let mut unmatched_gt = 0u32;
    for seq in &seqs {
        let (Some(g), Some(p)) = (gts.get(seq), preds.get(seq)) else {
            unmatched_gt += 1;
            continue;
        };
        let mask = match calib {
            Some(c) => Some(in_image_mask(c, &g.body.joints_in_cam_m)),
            None => g.in_image,
        };
        acc.add(&p.body, &g.body, mask, &format!("seq {seq}"))?;
        acc.track.push(TrackFrame {
            seq: *seq,
            ts_ns: p.ts_capture_ns.unwrap_or((*seq as f64 * 1e9 / fps) as u64),
            pred: p.body.joints_in_cam_m,
            gt: g.body.joints_in_cam_m,
            confidence: p.confidence,
        });
    }
    let unmatched_pred = preds.keys().filter(|s| !gts.contains_key(s)).count();
    for (count, what) in [
        (unmatched_gt as usize, format!("ground-truth lines without a prediction in {}", pred.display())),
        (unmatched_pred, format!("predictions without ground truth in {}", gt.display())),
        (gt_without as usize, format!("lines of {} without ground truth", gt.display())),
        (pred_without as usize, format!("lines of {} without joints", pred.display())),
    ] {
        if count > 0 {
            notes.push(format!("{count} {what}"));
        }
    }
    Ok(())
}
