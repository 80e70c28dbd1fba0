//! `f2m synth`: render a synthetic egocentric fisheye recording with ground truth.
//!
//! The open body model posed by the daily-activity prior, seen by a head-mounted
//! downward-looking fisheye through any lens of the lens module, in a random room; every
//! frame carries its SMPL parameters in the camera frame, the 3D and 2D joints and the
//! mount. Equal arguments give byte-identical files. See `docs/synth.md`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use f2m_runtime::lens::{file::parse_toml, Calibration, Lens};
use f2m_runtime::model::meta::ModelMeta;
use f2m_runtime::recording::{
    FrameLayout, GroundTruth, Header, NewFrame, SyncPolicy, Writer, WriterOptions,
};
use f2m_runtime::remap::{EquirectSpec, RemapEntry, RemapTable, Remapper, View};
use f2m_runtime::smpl::{npz::Npz, BodyModel};
use f2m_runtime::table::TableFile;

use crate::draw;
use f2m_synth::appearance::Split;
use f2m_synth::camera::default_calibration_toml;
use f2m_synth::camera::OutFormat;
use f2m_synth::generator::{Config, Generator};
use f2m_synth::pose::Activity;
use f2m_synth::style::Style;
use f2m_synth::tensors::TensorWriter;

/// Version of the generator's output for a given set of arguments; bumped whenever the
/// same arguments would produce different bytes.
pub const SYNTH_VERSION: u32 = 2;

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The recording to write (`.f2mrec`); optional when `--train-tensors` is given.
    #[arg(long, required_unless_present = "train_tensors")]
    pub out: Option<PathBuf>,
    /// Replace an existing `--out` (it is written to a temporary file and renamed over
    /// the old one only when complete, so a killed run leaves the old recording intact).
    #[arg(long)]
    pub force: bool,
    /// Also (or instead) write the model's training tensors to this directory:
    /// `images.npy`, `labels.npz`, `meta.json` as `models/fish2mesh/data.py` writes them,
    /// each frame remapped to the equirect input by the runtime's remap.
    #[arg(long, requires = "remap_source")]
    pub train_tensors: Option<PathBuf>,
    /// With `--train-tensors`: a directory holding `remap.f2mt` built for this lens by
    /// `f2m tables` (the equirect size and field of view come from the table).
    #[arg(long, group = "remap_source")]
    pub tables: Option<PathBuf>,
    /// With `--train-tensors`: a Fish2Mesh ONNX model whose `fish2mesh.input_hw` and
    /// `fish2mesh.fov_deg` give the equirect geometry (the table is built as `f2m tables`
    /// builds it).
    #[arg(long, group = "remap_source")]
    pub model: Option<PathBuf>,
    /// Number of frames.
    #[arg(long, default_value_t = 300)]
    pub frames: u32,
    /// Seed of motion, scene, light and noise (subjects depend on split and index only).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Calibration file (TOML, OpenCV YAML or OCamCalib); default `calib/default.toml`,
    /// or a 190-degree equidistant lens built in when that file is absent.
    #[arg(long)]
    pub lens: Option<PathBuf>,
    /// Image size `WxH`; only for the default lens (its focal length scales with it).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Which population the subjects come from.
    #[arg(long, value_enum, default_value_t = Split::Train)]
    pub split: Split,
    /// Which randomisation families to draw from: `train`, or `heldout` (lighting,
    /// clothing-pattern and background families that `train` never draws).
    #[arg(long, value_enum, default_value_t = Style::Train)]
    pub style: Style,
    /// Number of subjects (one clip each); default one per 90 frames.
    #[arg(long)]
    pub subjects: Option<u32>,
    /// Index of the first subject within the split's population.
    #[arg(long, default_value_t = 0)]
    pub first_subject: u32,
    /// Pixel format of the frames.
    #[arg(long, value_enum, default_value_t = OutFormat::Rgb24)]
    pub format: OutFormat,
    /// Frame rate of the clips (timestamps and motion).
    #[arg(long, default_value_t = 30.0)]
    pub fps: f32,
    /// SMPL-layout body model.
    #[arg(long)]
    pub body: Option<PathBuf>,
    /// Also write a 4 x 4 contact sheet (PNG) of 16 frames with the ground-truth skeleton.
    #[arg(long)]
    pub contact_sheet: Option<PathBuf>,
    /// No summary line.
    #[arg(long)]
    pub quiet: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WxH (e.g. 256x256), found {s:?}"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("width in {s:?}: expected a positive integer"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("height in {s:?}: expected a positive integer"))?;
    if !(16..=4096).contains(&w) || !(16..=4096).contains(&h) {
        return Err(format!("size {s:?}: expected 16 to 4096 pixels per side"));
    }
    Ok((w, h))
}

/// The workspace folder this binary was built from (for default paths).
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// `rel` in the current directory if it exists there, else in the workspace.
fn default_path(rel: &str) -> PathBuf {
    let here = PathBuf::from(rel);
    if here.exists() {
        here
    } else {
        workspace_root().join(rel)
    }
}

/// The calibration and the text recorded in the header.
fn calibration(a: &Args) -> anyhow::Result<(Calibration, String)> {
    if let Some(path) = &a.lens {
        let calib = Calibration::load(path)
            .with_context(|| format!("loading the lens calibration {}", path.display()))?;
        if let Some((w, h)) = a.size {
            if (w, h) != (calib.width_px, calib.height_px) {
                bail!(
                    "--size {w}x{h}: {} is calibrated for {}x{} (width_px/height_px); --size only applies to the default lens",
                    path.display(),
                    calib.width_px,
                    calib.height_px
                );
            }
        }
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        // The recording stores a calibration that parses on its own: the file as given when
        // it is a self-contained TOML (comments kept), else (an OpenCV YAML, an OCamCalib
        // file, a TOML importing one) the same calibration written as TOML.
        let self_contained = matches!(f2m_runtime::lens::file::CalibFormat::sniff(path, &text), f2m_runtime::lens::file::CalibFormat::Toml)
            && parse_toml(&text, "", None).is_ok_and(|c| c.fingerprint() == calib.fingerprint());
        let text = if self_contained { text } else { f2m_runtime::lens::file::to_toml(&calib) };
        return Ok((calib, text));
    }
    let default = default_path("calib/default.toml");
    if default.exists() {
        let text = std::fs::read_to_string(&default)
            .with_context(|| format!("reading {}", default.display()))?;
        let calib = parse_toml(&text, &default.display().to_string(), default.parent())
            .with_context(|| format!("loading the default lens {}", default.display()))?;
        match a.size {
            None => return Ok((calib, text)),
            Some((w, h)) if (w, h) == (calib.width_px, calib.height_px) => {
                return Ok((calib, text))
            }
            Some((w, h)) => {
                let Lens::Equidistant(l) = &calib.lens else {
                    bail!("--size: the default lens {} is not equidistant, so it cannot be rescaled; pass --lens", default.display())
                };
                // Same angles per pixel scale in both axes (the smaller ratio), centre kept
                // at the same relative position.
                let (sx, sy) = (
                    f64::from(w) / f64::from(calib.width_px),
                    f64::from(h) / f64::from(calib.height_px),
                );
                let rows = calib.cam_from_head.rotation.transpose().to_cols_array_2d();
                let t = calib.cam_from_head.translation_m;
                let text = format!(
                    "# {} rescaled by f2m synth --size {w}x{h}.\nformat = 1\nwidth_px = {w}\nheight_px = {h}\n\n[lens]\nmodel = \"equidistant\"\nf_px = {:.9}\ncx_px = {:.9}\ncy_px = {:.9}\nfov_deg = {:.9}\n\n[mount]\nrotation = [{:?}, {:?}, {:?}]\ntranslation_m = [{:?}, {:?}, {:?}]\n",
                    default.display(),
                    l.f_px * sx.min(sy),
                    l.cx_px * sx,
                    l.cy_px * sy,
                    2.0 * calib.lens.max_theta_rad().to_degrees(),
                    rows[0], rows[1], rows[2], t.x, t.y, t.z
                );
                let scaled = parse_toml(&text, "<rescaled default lens>", None)
                    .context("rescaling the default lens")?;
                return Ok((scaled, text));
            }
        }
    }
    let (w, h) = a.size.unwrap_or((256, 256));
    let text = default_calibration_toml(w, h);
    let calib = parse_toml(&text, "<built-in lens>", None).context("building the built-in lens")?;
    Ok((calib, text))
}

/// The equirect remap of the training tensors: the runtime's [`Remapper`] bound to the
/// synthesised frames' layout, from a table file of `f2m tables` or built from a model's
/// geometry with the same code `f2m tables` runs.
fn remapper(
    a: &Args,
    calib: &Calibration,
    layout: FrameLayout,
) -> anyhow::Result<(Remapper<Vec<RemapEntry>>, EquirectSpec, String)> {
    let (table, spec, what) = if let Some(dir) = &a.tables {
        let path = dir.join("remap.f2mt");
        let file = TableFile::open(&path).with_context(|| {
            format!("--tables: reading {} (build it with `f2m tables --calib <lens> --model <onnx> --out {}`)", path.display(), dir.display())
        })?;
        let t = file.table();
        let h = t.header();
        if h.calibration != calib.fingerprint() {
            bail!(
                "{}: field `calibration`: expected {:#018x} (the fingerprint of the lens synth renders with), found {:#018x}; build the tables for this lens with `f2m tables --calib <the --lens file>`",
                path.display(),
                calib.fingerprint(),
                h.calibration
            );
        }
        let view = RemapTable::from_table(&t).with_context(|| format!("{}: not a usable remap table", path.display()))?;
        let (ow, oh) = view.out_size();
        let (sw, sh) = view.src_size();
        let table = RemapTable::new(sw, sh, ow, oh, view.entries().to_vec())
            .with_context(|| format!("{}: copying the remap table", path.display()))?;
        let spec = EquirectSpec {
            width_px: ow,
            height_px: oh,
            fov_h_deg: f64::from(h.params[2]) / 1000.0,
            fov_v_deg: f64::from(h.params[3]) / 1000.0,
            // params 4..7: the view's turn and centre (millidegrees as i32 bits), as
            // `RemapTable::encode` writes them
            view: View {
                rot_ccw_deg: h.params[4] as u16,
                center_lon_deg: f64::from(h.params[5] as i32) / 1000.0,
                center_lat_deg: f64::from(h.params[6] as i32) / 1000.0,
            },
        };
        (table, spec, format!("runtime Remapper, table {}", path.display()))
    } else if let Some(model) = &a.model {
        let meta = ModelMeta::from_onnx(model)
            .with_context(|| format!("--model: reading the model {}", model.display()))?;
        let spec = meta.equirect_spec();
        let table = RemapTable::build(calib, &spec).context("building the remap table")?;
        (table, spec, format!("runtime Remapper, table built for {} (f2m tables' code)", model.display()))
    } else {
        bail!("--train-tensors: expected --tables DIR or --model ONNX for the equirect geometry");
    };
    let remapper = Remapper::new(table, layout).context("binding the remap table to the synthesised frames")?;
    Ok((remapper, spec, what))
}

/// The training-tensor output: the remapper, its output buffer and the writer.
struct TensorOut {
    remapper: Remapper<Vec<RemapEntry>>,
    spec: EquirectSpec,
    remap_what: String,
    equirect: Vec<u8>,
    writer: TensorWriter,
    subjects: Vec<u32>,
}

impl TensorOut {
    fn push(&mut self, payload: &[u8], gt: &GroundTruth) -> anyhow::Result<()> {
        self.remapper
            .remap_rgb8(payload, &mut self.equirect)
            .context("remapping a synthesised frame")?;
        self.writer.push(&self.equirect, gt)?;
        if self.subjects.last() != Some(&gt.subject_id) {
            self.subjects.push(gt.subject_id);
        }
        Ok(())
    }
}

/// The 4 x 4 contact sheet of 16 frames spread evenly over the run.
struct Sheet {
    pick: Vec<u32>,
    w: usize,
    h: usize,
    data: Vec<u8>,
    tile: Vec<u8>,
}

impl Sheet {
    fn new(frames: u32, w: usize, h: usize) -> Self {
        Self {
            pick: (0..16u32)
                .map(|i| ((2 * i + 1) as u64 * u64::from(frames) / 32) as u32)
                .collect(),
            w,
            h,
            data: vec![0u8; 4 * w * 4 * h * 3],
            tile: vec![0u8; w * h * 3],
        }
    }

    fn offer(&mut self, global: u32, rgb8: &[u8], gt: &GroundTruth) {
        let Some(slot) = self.pick.iter().position(|&p| p == global) else {
            return;
        };
        let (w, h) = (self.w, self.h);
        self.tile.copy_from_slice(rgb8);
        let mut c = draw::Canvas {
            width: w,
            height: h,
            data: &mut self.tile,
        };
        let r = (w.min(h) as f32 / 160.0).max(0.6);
        let left: u32 = [1u32, 4, 7, 10, 13, 16, 18, 20, 22]
            .iter()
            .map(|j| 1 << j)
            .sum();
        c.skeleton(&gt.joints_2d_px, gt.in_image, &draw::SMPL_PARENTS, [255, 230, 40], [255, 60, 40], r);
        c.skeleton(&gt.joints_2d_px, gt.in_image & left, &draw::SMPL_PARENTS, [40, 220, 255], [40, 120, 255], r);
        let (tx, ty) = (slot % 4, slot / 4);
        for y in 0..h {
            let dst = ((ty * h + y) * 4 * w + tx * w) * 3;
            self.data[dst..dst + w * 3].copy_from_slice(&self.tile[y * w * 3..(y + 1) * w * 3]);
        }
    }

    fn save(self, path: &Path) -> anyhow::Result<()> {
        image::RgbImage::from_raw((4 * self.w) as u32, (4 * self.h) as u32, self.data)
            .context("contact sheet buffer")?
            .save(path)
            .with_context(|| format!("writing the contact sheet {}", path.display()))
    }
}

/// The lens as `meta.json` lists it (data.py's `lens_from_toml` keys, plus the model),
/// in f64 as calibrated (`labels.npz` holds the same values as f32).
fn lens_json(calib: &Calibration) -> anyhow::Result<serde_json::Value> {
    // Fails, naming the lens model, where labels.npz could not describe the lens.
    f2m_synth::tensors::lens_vector(&calib.lens)?;
    let (fx, fy, cx, cy, k) = match &calib.lens {
        Lens::Equidistant(l) => (l.f_px, l.f_px, l.cx_px, l.cy_px, [0.0; 4]),
        Lens::KannalaBrandt(l) => (l.fx_px, l.fy_px, l.cx_px, l.cy_px, l.k),
        _ => bail!("lens model {}: not expressible as fx fy cx cy k1..k4", calib.lens.model_name()),
    };
    Ok(serde_json::json!({
        "model": calib.lens.model_name(),
        "fx": fx, "fy": fy, "cx": cx, "cy": cy, "k": k,
        "width": calib.width_px, "height": calib.height_px,
        "fov_deg": 2.0 * calib.lens.max_theta_rad().to_degrees(),
    }))
}

use super::recording::partial_path;

/// `--train-tensors DIR`: the remapper and the tensor writer (a previous run's
/// `meta.json` removed first, so an interrupted run never looks complete).
fn open_tensors(a: &Args, calib: &Calibration, layout: FrameLayout) -> anyhow::Result<Option<TensorOut>> {
    Ok(match &a.train_tensors {
    Some(dir) => {
        let (remapper, spec, remap_what) = remapper(a, calib, layout)?;
        // meta.json marks a complete set: drop a previous run's before overwriting
        // its images, so an interrupted run never looks complete.
        let stale = dir.join("meta.json");
        if stale.exists() {
            std::fs::remove_file(&stale)
                .with_context(|| format!("removing the previous {}", stale.display()))?;
        }
        let writer = TensorWriter::create(
            dir,
            u64::from(a.frames),
            spec.height_px,
            spec.width_px,
            &calib.lens,
            (calib.width_px, calib.height_px),
        )
        .with_context(|| format!("--train-tensors {}", dir.display()))?;
        Some(TensorOut {
            equirect: vec![0u8; remapper.rgb8_len()],
            remapper,
            spec,
            remap_what,
            writer,
            subjects: Vec::new(),
        })
    }
    None => None,
})
}

/// `--out`: the recording writer (to a partial file, renamed when complete), its header
/// carrying the calibration and the synth's settings.
fn open_recording(
    a: &Args,
    calib_text: &str,
    producer: &str,
    subjects: u32,
    body_path: &Path,
    body: &BodyModel,
) -> anyhow::Result<Option<Writer>> {
    Ok(match &a.out {
    Some(out) => {
        let header = Header::new(calib_text.to_string())
            .with_meta("producer", producer.to_string())
            .with_meta("synth_version", SYNTH_VERSION.to_string())
            .with_meta("synth_seed", a.seed.to_string())
            .with_meta("split", a.split.name())
            .with_meta("style", a.style.name())
            .with_meta("subjects", subjects.to_string())
            .with_meta("first_subject", a.first_subject.to_string())
            .with_meta("fps", format!("{}", a.fps))
            .with_meta(
                "body_model",
                body_path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            )
            .with_meta("body_vertices", body.num_vertices().to_string());
        if out.exists() && !a.force {
            anyhow::bail!("{}: already exists; pass --force to replace it (it is replaced only once the new recording is complete)", out.display());
        }
        Some(
            Writer::create(
                partial_path(out),
                &header,
                WriterOptions {
                    sync: SyncPolicy::OnClose,
                    write_index: true,
                },
            )
            .with_context(|| format!("creating {}", out.display()))?,
        )
    }
    None => None,
})
}

/// Close the training tensors with their `meta.json` (what makes the set complete).
fn finish_tensors(
    t: TensorOut,
    a: &Args,
    calib: &Calibration,
    global: u32,
    producer: &str,
    render_s: f64,
) -> anyhow::Result<()> {
    let mut subjects_seen = t.subjects.clone();
    subjects_seen.sort_unstable();
    subjects_seen.dedup();
    let meta = serde_json::json!({
        "n": global,
        "input_hw": [t.spec.height_px, t.spec.width_px],
        "fov_deg": [t.spec.fov_h_deg, t.spec.fov_v_deg],
        "split": a.split.name(),
        "subjects": subjects_seen.len(),
        "first_subject": a.first_subject,
        "lens": lens_json(calib)?,
        "calibration_fingerprint": format!("{:#018x}", calib.fingerprint()),
        "remap": t.remap_what,
        "style": a.style.name(),
        "activities": Activity::ALL.iter().map(|x| x.name()).collect::<Vec<_>>(),
        "seed": a.seed,
        "fps": a.fps,
        "format": a.format.name(),
        "producer": producer,
        "synth_version": SYNTH_VERSION,
        "recordings": a.out.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "seconds": render_s,
    });
    let dir = t.writer.finish(&meta)?;
    if !a.quiet {
        eprintln!(
            "f2m synth: training tensors {} frames {}x{} -> {}",
            global,
            t.spec.width_px,
            t.spec.height_px,
            dir.display()
        );
    }
    Ok(())
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.frames == 0 {
        bail!("--frames: expected at least 1 frame");
    }
    if !(a.fps.is_finite() && a.fps > 0.0 && a.fps <= 1000.0) {
        bail!("--fps: expected a frame rate in (0, 1000], found {}", a.fps);
    }
    let subjects = a.subjects.unwrap_or_else(|| a.frames.div_ceil(90)).max(1);
    let body_path = a
        .body
        .clone()
        .unwrap_or_else(|| default_path("models/body/open_body.npz"));
    let body = BodyModel::load(&body_path)
        .with_context(|| format!("loading the body model {}", body_path.display()))?;
    let weights = Npz::open(&body_path)
        .and_then(|mut z| z.f64("weights"))
        .with_context(|| format!("reading `weights` from {}", body_path.display()))?;
    let (calib, calib_text) = calibration(&a)?;
    let cfg = Config {
        frames: a.frames,
        seed: a.seed,
        split: a.split,
        subjects,
        first_subject: a.first_subject,
        fps: a.fps,
        format: a.format,
        style: a.style,
    };
    let mut gen =
        Generator::new(&body, &weights.data, &calib, cfg).context("setting up the renderer")?;
    let (w, h) = (gen.width(), gen.height());
    let layout = FrameLayout {
        pixel_format: a.format.pixel_format(),
        width_px: w as u32,
        height_px: h as u32,
        stride_bytes: (w * a.format.bytes_per_pixel()) as u32,
    };
    let producer = format!(
        "f2m synth {} (synth v{SYNTH_VERSION})",
        env!("CARGO_PKG_VERSION")
    );

    let mut tensors = open_tensors(&a, &calib, layout)?;
    let mut writer = open_recording(&a, &calib_text, &producer, subjects, &body_path, &body)?;
    let mut sheet = a.contact_sheet.as_ref().map(|_| Sheet::new(a.frames, w, h));

    let mut activity_frames = [0u32; Activity::ALL.len()];
    let start = Instant::now();
    let mut global = 0u32;
    for k in 0..subjects {
        let (_, n) = gen.clip_range(k);
        if n == 0 {
            continue;
        }
        gen.start_clip(k, n)?;
        for f in 0..n {
            let info = gen.render(f)?;
            if let Some(i) = Activity::ALL.iter().position(|x| *x == info.activity) {
                activity_frames[i] += 1;
            }
            let ts_capture_ns = (f64::from(global) * 1e9 / f64::from(a.fps)).round() as u64;
            if let Some(writer) = writer.as_mut() {
                writer
                    .write_frame(&NewFrame {
                        v4l2_sequence: global,
                        ts_capture_ns,
                        layout,
                        payload: gen.payload(),
                        ground_truth: Some(gen.ground_truth()),
                    })
                    .with_context(|| format!("writing frame {global}"))?;
            }
            if let Some(t) = tensors.as_mut() {
                t.push(gen.payload(), gen.ground_truth())
                    .with_context(|| format!("training tensors, frame {global}"))?;
                if let Some(i) = Activity::ALL.iter().position(|x| *x == info.activity) {
                    t.writer.set_activity(i as u8);
                }
            }
            if let Some(sheet) = sheet.as_mut() {
                sheet.offer(global, gen.rgb8(), gen.ground_truth());
            }
            global += 1;
        }
    }
    let render_s = start.elapsed().as_secs_f64();
    let fps_render = f64::from(global) / render_s.max(1e-9);
    let report = match (writer, &a.out) {
        (Some(wr), Some(out)) => {
            let r = wr.finish().with_context(|| format!("finishing {}", out.display()))?;
            std::fs::rename(partial_path(out), out)
                .with_context(|| format!("renaming {} to {}", partial_path(out).display(), out.display()))?;
            Some((r, out))
        }
        _ => None,
    };
    if let Some(t) = tensors {
        finish_tensors(t, &a, &calib, global, &producer, render_s)?;
    }
    if let (Some(path), Some(sheet)) = (&a.contact_sheet, sheet) {
        sheet.save(path)?;
    }
    if !a.quiet {
        let dest = match &report {
            Some((r, out)) => format!("{} ({} bytes)", out.display(), r.file_len),
            None => "no recording".to_string(),
        };
        eprintln!(
            "f2m synth: {} frames ({}x{} {}, style {}) of {} {} subjects in {:.2} s ({:.0} frames/s) -> {}",
            global,
            w,
            h,
            a.format.name(),
            a.style.name(),
            subjects,
            a.split.name(),
            render_s,
            fps_render,
            dest
        );
        let mix: Vec<String> = Activity::ALL
            .iter()
            .zip(activity_frames.iter())
            .filter(|(_, n)| **n > 0)
            .map(|(act, n)| format!("{} {}", act.name(), n))
            .collect();
        eprintln!("f2m synth: frames per activity: {}", mix.join(", "));
    }
    Ok(())
}
