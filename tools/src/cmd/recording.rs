//! `f2m recording info | export | import`: inspect a `.f2mrec` recording, turn it into
//! PNG frames plus `gt.jsonl`, or build one from a folder of images.
//! Format: `docs/recording.md`.

use std::collections::BTreeMap;
use std::fs;
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;

use anyhow::{bail, Context};
use f2m_runtime::frame::jpeg_size;
use f2m_runtime::smpl::NUM_JOINTS;
use f2m_runtime::recording::{
    gt_flags, to_rgb8, FrameLayout, GroundTruth, Header, NewFrame, PixelFormat, Reader, SyncPolicy,
    Writer, WriterOptions,
};
use serde_json::{json, Map, Value};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    cmd: Sub,
}

#[derive(clap::Subcommand)]
enum Sub {
    /// Frame count, format, duration, fps, ground truth, calibration, damage.
    Info(InfoArgs),
    /// Write PNG frames, gt.jsonl and calibration.toml into a folder.
    Export(ExportArgs),
    /// Build a recording from a folder of PNG/JPEG frames (and gt.jsonl if present).
    Import(ImportArgs),
}

#[derive(clap::Args)]
struct InfoArgs {
    recording: PathBuf,
    /// Only check record headers (skip reading payloads and their CRCs).
    #[arg(long)]
    quick: bool,
}

#[derive(clap::Args)]
struct ExportArgs {
    recording: PathBuf,
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct ImportArgs {
    /// Folder of .png / .jpg / .jpeg frames, sorted by name; optional gt.jsonl.
    dir: PathBuf,
    /// Lens calibration (TOML), stored in the recording as text.
    #[arg(long)]
    calib: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing `--out` (written to `<out>.partial` and renamed over it only
    /// when complete, so a failed import leaves the old recording intact).
    #[arg(long)]
    force: bool,
    /// Frame rate for timestamps (`ts = i * 1e9 / fps`); default: gt.jsonl's
    /// `ts_capture_ns`, else 30.
    #[arg(long)]
    fps: Option<f64>,
}

/// Where a recording is written until it is complete (then renamed over the output).
pub(crate) fn partial_path(out: &std::path::Path) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    match a.cmd {
        Sub::Info(a) => info(&a),
        Sub::Export(a) => export(&a),
        Sub::Import(a) => import(&a),
    }
}

fn info(a: &InfoArgs) -> anyhow::Result<()> {
    let mut r = Reader::open(&a.recording)?;
    let rep = r.report().clone();
    let n = r.frame_count();
    println!(
        "file: {} ({} bytes, format version {})",
        a.recording.display(),
        rep.file_len,
        r.header().version
    );
    let how = if rep.indexed {
        "index footer"
    } else {
        "header scan"
    };
    println!(
        "frames: {n} (opened by {how}{})",
        rep.index_ignored
            .map(|w| format!("; index ignored: {w}"))
            .unwrap_or_default()
    );
    let mut formats: BTreeMap<String, u32> = BTreeMap::new();
    let (mut first_ts, mut last_ts) = (None, None);
    let (mut with_gt, mut bad) = (0u32, Vec::new());
    let mut buf = Vec::new();
    for i in 0..n {
        let res = if a.quick {
            r.read_meta(i).map(|m| (m, m.gt_len > 0))
        } else {
            r.read_frame(i, &mut buf)
                .map(|f| (f.meta, f.ground_truth.is_some()))
        };
        match res {
            Ok((m, gt)) => {
                let l = m.layout;
                *formats
                    .entry(format!(
                        "{} {}x{} (stride {})",
                        l.pixel_format, l.width_px, l.height_px, l.stride_bytes
                    ))
                    .or_default() += 1;
                first_ts.get_or_insert(m.ts_capture_ns);
                last_ts = Some(m.ts_capture_ns);
                with_gt += u32::from(gt);
            }
            Err(e) => bad.push(e.to_string()),
        }
    }
    for (f, c) in &formats {
        println!("pixel format: {f}: {c} frames");
    }
    if let (Some(t0), Some(t1)) = (first_ts, last_ts) {
        let dur_s = t1.saturating_sub(t0) as f64 * 1e-9;
        let good = n as usize - bad.len();
        let fps = if dur_s > 0.0 {
            (good.saturating_sub(1)) as f64 / dur_s
        } else {
            0.0
        };
        println!("duration: {dur_s:.3} s, mean fps: {fps:.2}");
    }
    println!("ground truth: {with_gt} of {n} frames");
    println!("calibration: {}", calibration_summary(r.calibration_toml()));
    for (k, v) in &r.header().metadata {
        println!("metadata: {k} = {v}");
    }
    println!(
        "corrupt frames: {}{}",
        bad.len(),
        if a.quick { " (headers only)" } else { "" }
    );
    for e in bad.iter().take(20) {
        println!("  {e}");
    }
    for d in &rep.damaged {
        println!(
            "damaged region: bytes {}..{} (frames {}..{})",
            d.offset,
            d.offset + d.len,
            d.first_frame,
            d.first_frame + d.frames
        );
    }
    match rep.truncated_tail {
        Some(t) => println!("{t}"),
        None => println!("truncated tail: none"),
    }
    Ok(())
}

fn calibration_summary(text: &str) -> String {
    if text.trim().is_empty() {
        return "none stored".into();
    }
    let mut s = format!("{} bytes of TOML", text.len());
    match text.parse::<toml::Table>() {
        Ok(t) => {
            let items: Vec<String> = t
                .iter()
                .map(|(k, v)| match v {
                    toml::Value::Table(sub) => format!("[{k}] ({} keys)", sub.len()),
                    toml::Value::Array(a) => format!("{k} = [{} items]", a.len()),
                    v => format!("{k} = {v}"),
                })
                .collect();
            s.push_str(&format!(": {}", items.join(", ")));
        }
        Err(e) => s.push_str(&format!(" (does not parse: {})", e.message())),
    }
    s
}

/// An f32 as its shortest decimal (reads back to the same f32); NaN/inf as null.
fn num(x: f32) -> Value {
    let shortest: f64 = format!("{x}").parse().unwrap_or(f64::NAN);
    serde_json::Number::from_f64(shortest).map_or(Value::Null, Value::Number)
}

fn rows<const N: usize>(a: &[[f32; N]]) -> Value {
    Value::Array(
        a.iter()
            .map(|r| Value::Array(r.iter().map(|&x| num(x)).collect()))
            .collect(),
    )
}

fn gt_json(line: &mut Map<String, Value>, g: &GroundTruth) {
    line.insert("subject_id".into(), json!(g.subject_id));
    line.insert(
        "betas".into(),
        Value::Array(g.betas.iter().map(|&x| num(x)).collect()),
    );
    line.insert("pose_axis_angle".into(), rows(&g.pose_axis_angle));
    line.insert(
        "transl_m".into(),
        Value::Array(g.transl_m.iter().map(|&x| num(x)).collect()),
    );
    line.insert("joints_in_cam_m".into(), rows(&g.joints_in_cam_m));
    line.insert("joints_2d_px".into(), rows(&g.joints_2d_px));
    let mount = if g.flags & gt_flags::MOUNT_KNOWN != 0 {
        rows(&g.cam_from_head)
    } else {
        Value::Null
    };
    line.insert("cam_from_head".into(), mount);
    line.insert("in_image".into(), json!(g.in_image));
    line.insert("visible".into(), json!(g.visible));
    line.insert(
        "occlusion_tested".into(),
        json!(g.flags & gt_flags::OCCLUSION_TESTED != 0),
    );
}

fn export(a: &ExportArgs) -> anyhow::Result<()> {
    let mut r = Reader::open(&a.recording)?;
    fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let calib_path = a.out.join("calibration.toml");
    fs::write(&calib_path, r.calibration_toml())
        .with_context(|| format!("writing {}", calib_path.display()))?;
    // The index is written last and renamed into place when every frame is out: an export
    // that fails or is killed midway leaves no `gt.jsonl` that looks complete.
    let gt_path = a.out.join("gt.jsonl");
    let gt_partial = partial_path(&gt_path);
    let mut gt_out = BufWriter::new(
        fs::File::create(&gt_partial).with_context(|| format!("creating {}", gt_partial.display()))?,
    );
    let n = r.frame_count();
    let (mut buf, mut rgb) = (Vec::new(), Vec::new());
    let (mut written, mut skipped) = (0u32, 0u32);
    for i in 0..n {
        let f = match r.read_frame(i, &mut buf) {
            Ok(f) => f,
            Err(e) if e.is_corrupt_frame() => {
                eprintln!("warning: skipping {e}");
                skipped += 1;
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let l = f.meta.layout;
        rgb.resize(l.rgb8_len(), 0);
        let name = format!("frame_{i:06}.png");
        let png = a.out.join(&name);
        match to_rgb8(&l, f.payload, &mut rgb) {
            Ok(()) => image::save_buffer(
                &png,
                &rgb,
                l.width_px,
                l.height_px,
                image::ExtendedColorType::Rgb8,
            )
            .with_context(|| format!("writing {}", png.display()))?,
            Err(e) => {
                eprintln!(
                    "warning: {}: frame {i}: {e}; no PNG written",
                    a.recording.display()
                );
                skipped += 1;
                continue;
            }
        }
        let mut line = Map::new();
        line.insert("index".into(), json!(i));
        line.insert("file".into(), json!(name));
        line.insert("seq".into(), json!(f.meta.v4l2_sequence));
        line.insert("ts_capture_ns".into(), json!(f.meta.ts_capture_ns));
        if let Some(g) = &f.ground_truth {
            gt_json(&mut line, g);
        }
        serde_json::to_writer(&mut gt_out, &Value::Object(line))?;
        gt_out.write_all(b"\n")?;
        written += 1;
    }
    gt_out
        .flush()
        .with_context(|| format!("writing {}", gt_partial.display()))?;
    drop(gt_out);
    fs::rename(&gt_partial, &gt_path)
        .with_context(|| format!("renaming {} to {}", gt_partial.display(), gt_path.display()))?;
    println!(
        "exported {written} of {n} frames to {} ({skipped} skipped)",
        a.out.display()
    );
    if let Some(t) = r.report().truncated_tail {
        println!("{t}");
    }
    Ok(())
}

fn field<'v>(line: &'v Map<String, Value>, key: &str, at: &str) -> anyhow::Result<&'v Value> {
    line.get(key)
        .with_context(|| format!("{at}: missing field `{key}`"))
}

fn f32_of(v: &Value, at: &str, key: &str) -> anyhow::Result<f32> {
    match v {
        Value::Null => Ok(f32::NAN),
        Value::Number(n) => n
            .as_f64()
            .map(|x| x as f32)
            .with_context(|| format!("{at}: field `{key}`: expected a number")),
        _ => bail!("{at}: field `{key}`: expected a number or null, found {v}"),
    }
}

fn vec_of<const N: usize>(v: &Value, at: &str, key: &str) -> anyhow::Result<[f32; N]> {
    let a = v
        .as_array()
        .filter(|a| a.len() == N)
        .with_context(|| format!("{at}: field `{key}`: expected {N} numbers"))?;
    let mut out = [0f32; N];
    for (o, x) in out.iter_mut().zip(a) {
        *o = f32_of(x, at, key)?;
    }
    Ok(out)
}

fn mat_of<const M: usize, const N: usize>(
    v: &Value,
    at: &str,
    key: &str,
) -> anyhow::Result<[[f32; N]; M]> {
    let a = v
        .as_array()
        .filter(|a| a.len() == M)
        .with_context(|| format!("{at}: field `{key}`: expected {M} rows of {N} numbers"))?;
    let mut out = [[0f32; N]; M];
    for (o, r) in out.iter_mut().zip(a) {
        *o = vec_of::<N>(r, at, key)?;
    }
    Ok(out)
}

fn u32_of(line: &Map<String, Value>, key: &str, at: &str) -> anyhow::Result<Option<u64>> {
    match line.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => v.as_u64().map(Some).with_context(|| {
            format!("{at}: field `{key}`: expected a non-negative integer, found {v}")
        }),
    }
}

/// One gt.jsonl line: sequence, timestamp and (when `joints_in_cam_m` is present) ground truth.
struct GtLine {
    seq: Option<u64>,
    ts_capture_ns: Option<u64>,
    gt: Option<GroundTruth>,
}

fn parse_gt_line(text: &str, at: &str, width_px: u32, height_px: u32) -> anyhow::Result<GtLine> {
    let v: Value = serde_json::from_str(text).with_context(|| format!("{at}: not JSON"))?;
    let line = v
        .as_object()
        .with_context(|| format!("{at}: expected a JSON object"))?;
    let seq = u32_of(line, "seq", at)?;
    let ts_capture_ns = u32_of(line, "ts_capture_ns", at)?;
    if !line.contains_key("joints_in_cam_m") {
        return Ok(GtLine {
            seq,
            ts_capture_ns,
            gt: None,
        });
    }
    let mut g = GroundTruth {
        subject_id: u32_of(line, "subject_id", at)?.unwrap_or(0) as u32,
        betas: vec_of::<10>(field(line, "betas", at)?, at, "betas")?,
        pose_axis_angle: mat_of::<NUM_JOINTS, 3>(
            field(line, "pose_axis_angle", at)?,
            at,
            "pose_axis_angle",
        )?,
        transl_m: vec_of::<3>(field(line, "transl_m", at)?, at, "transl_m")?,
        joints_in_cam_m: mat_of::<NUM_JOINTS, 3>(
            field(line, "joints_in_cam_m", at)?,
            at,
            "joints_in_cam_m",
        )?,
        joints_2d_px: mat_of::<NUM_JOINTS, 2>(field(line, "joints_2d_px", at)?, at, "joints_2d_px")?,
        ..GroundTruth::default()
    };
    if let Some(m) = line.get("cam_from_head").filter(|m| !m.is_null()) {
        g.cam_from_head = mat_of::<3, 4>(m, at, "cam_from_head")?;
        g.flags |= gt_flags::MOUNT_KNOWN;
    }
    // Without masks: in_image from the 2D joints inside the image.
    let inside = g.joints_2d_px.iter().enumerate().fold(0u32, |m, (j, p)| {
        let ok = p[0] >= 0.0 && p[1] >= 0.0 && p[0] < width_px as f32 && p[1] < height_px as f32;
        m | (u32::from(ok) << j)
    });
    g.in_image = u32_of(line, "in_image", at)?.map_or(inside, |x| x as u32);
    g.visible = u32_of(line, "visible", at)?.map_or(g.in_image, |x| x as u32);
    if line
        .get("occlusion_tested")
        .and_then(Value::as_bool)
        .unwrap_or(false)
    {
        g.flags |= gt_flags::OCCLUSION_TESTED;
    }
    Ok(GtLine {
        seq,
        ts_capture_ns,
        gt: Some(g),
    })
}

enum Source {
    Png(PathBuf),
    Jpeg(PathBuf),
}

fn import(a: &ImportArgs) -> anyhow::Result<()> {
    let calib = fs::read_to_string(&a.calib)
        .with_context(|| format!("reading calibration {}", a.calib.display()))?;
    // Validate it exactly as replay will read it back from the recording (the stored text,
    // parsed as TOML with no directory to resolve imports against), so a recording that
    // replay would refuse is never written.
    f2m_runtime::lens::file::parse_toml(&calib, &a.calib.display().to_string(), None).with_context(|| {
        format!(
            "--calib {}: a recording stores its calibration as self-contained TOML (calib/default.toml's layout, \
             no `import` of another file), and this one does not load as such",
            a.calib.display()
        )
    })?;
    if let Some(fps) = a.fps {
        if !(fps.is_finite() && fps > 0.0) {
            bail!("--fps: expected a positive frame rate, found {fps}");
        }
    }
    let mut frames = Vec::new();
    for e in fs::read_dir(&a.dir).with_context(|| format!("reading {}", a.dir.display()))? {
        let p = e?.path();
        let ext = p
            .extension()
            .and_then(|x| x.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("png") => frames.push(Source::Png(p)),
            Some("jpg" | "jpeg") => frames.push(Source::Jpeg(p)),
            _ => {}
        }
    }
    let path_of = |s: &Source| match s {
        Source::Png(p) | Source::Jpeg(p) => p.clone(),
    };
    frames.sort_by_key(|s| path_of(s).file_name().map(|n| n.to_os_string()));
    if frames.is_empty() {
        bail!(
            "{}: expected .png or .jpg frames, found none",
            a.dir.display()
        );
    }
    // Frame size from the first frame; every other frame must match.
    let size_of = |s: &Source| -> anyhow::Result<(u32, u32)> {
        let p = path_of(s);
        Ok(match s {
            Source::Png(_) => image::ImageReader::open(&p)?
                .with_guessed_format()?
                .into_dimensions()
                .with_context(|| format!("{}: reading PNG size", p.display()))?,
            Source::Jpeg(_) => jpeg_size(&fs::read(&p)?)
                .with_context(|| format!("{}: reading JPEG size", p.display()))?,
        })
    };
    let (w, h) = size_of(&frames[0])?;
    let gt_path = a.dir.join("gt.jsonl");
    let gt_lines = if gt_path.exists() {
        let f =
            fs::File::open(&gt_path).with_context(|| format!("opening {}", gt_path.display()))?;
        let mut lines = Vec::new();
        for (k, l) in std::io::BufReader::new(f).lines().enumerate() {
            let l = l.with_context(|| format!("reading {}", gt_path.display()))?;
            if l.trim().is_empty() {
                continue;
            }
            lines.push(parse_gt_line(
                &l,
                &format!("{} line {}", gt_path.display(), k + 1),
                w,
                h,
            )?);
        }
        if lines.len() != frames.len() {
            bail!(
                "{}: expected one line per frame ({} frames), found {} lines",
                gt_path.display(),
                frames.len(),
                lines.len()
            );
        }
        Some(lines)
    } else {
        None
    };
    let header = Header::new(calib)
        .with_meta(
            "producer",
            format!("f2m recording import {}", env!("CARGO_PKG_VERSION")),
        )
        .with_meta("source", a.dir.display().to_string());
    if a.out.exists() && !a.force {
        bail!("{}: already exists; pass --force to replace it (it is replaced only once the import is complete)", a.out.display());
    }
    let partial = partial_path(&a.out);
    let result = (|| -> anyhow::Result<_> {
    let mut wr = Writer::create(
        &partial,
        &header,
        WriterOptions {
            sync: SyncPolicy::OnClose,
            write_index: true,
        },
    )?;
    let fps = a.fps.unwrap_or(30.0);
    for (i, src) in frames.iter().enumerate() {
        let p = path_of(src);
        let size = size_of(src)?;
        if size != (w, h) {
            bail!(
                "{}: expected a {w}x{h} frame (the size of {}), found {}x{}",
                p.display(),
                path_of(&frames[0]).display(),
                size.0,
                size.1
            );
        }
        let (layout, bytes) = match src {
            Source::Png(_) => {
                let img = image::open(&p)
                    .with_context(|| format!("{}: decoding PNG", p.display()))?
                    .to_rgb8();
                (
                    FrameLayout {
                        pixel_format: PixelFormat::Rgb24,
                        width_px: w,
                        height_px: h,
                        stride_bytes: w * 3,
                    },
                    img.into_raw(),
                )
            }
            Source::Jpeg(_) => {
                let jpeg = fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
                (
                    FrameLayout {
                        pixel_format: PixelFormat::Mjpeg,
                        width_px: w,
                        height_px: h,
                        stride_bytes: 0,
                    },
                    jpeg,
                )
            }
        };
        let line = gt_lines.as_ref().and_then(|g| g.get(i));
        let from_fps = (i as f64 * 1e9 / fps).round() as u64;
        let ts_capture_ns = match (a.fps, line.and_then(|l| l.ts_capture_ns)) {
            (None, Some(t)) => t,
            _ => from_fps,
        };
        let v4l2_sequence = line.and_then(|l| l.seq).unwrap_or(i as u64) as u32;
        wr.write_frame(&NewFrame {
            v4l2_sequence,
            ts_capture_ns,
            layout,
            payload: &bytes,
            ground_truth: line.and_then(|l| l.gt.as_ref()),
        })
        .with_context(|| format!("{}", p.display()))?;
    }
    Ok(wr.finish()?)
    })();
    let done = match result {
        Ok(done) => {
            fs::rename(&partial, &a.out)
                .with_context(|| format!("renaming {} to {}", partial.display(), a.out.display()))?;
            done
        }
        Err(e) => {
            let _ = fs::remove_file(&partial);
            return Err(e);
        }
    };
    println!(
        "imported {} frames ({w}x{h}) into {} ({} bytes)",
        done.frames,
        a.out.display(),
        done.file_len
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("f2m-cli-recording-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    /// A recording -> export -> import gives the same RGB frames and ground truth.
    #[test]
    fn export_then_import_round_trips() {
        let d = tmpdir("rt");
        let src = d.join("src.f2mrec");
        let calib = include_str!("../../../calib/default.toml");
        let mut w = Writer::create(&src, &Header::new(calib), WriterOptions::default()).unwrap();
        let (width, height) = (6u32, 4u32);
        let mut g = GroundTruth {
            subject_id: 9,
            flags: gt_flags::MOUNT_KNOWN | gt_flags::OCCLUSION_TESTED,
            ..Default::default()
        };
        g.betas[3] = 0.25;
        g.joints_in_cam_m[5] = [0.1, -0.2, 0.3];
        g.joints_2d_px[1] = [f32::NAN, f32::NAN];
        g.cam_from_head = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.1],
            [0.0, 0.0, 1.0, 0.0],
        ];
        g.visible = 0b101;
        g.in_image = 0b111;
        let mut payloads = Vec::new();
        for i in 0..3u32 {
            let p: Vec<u8> = (0..width * height * 3)
                .map(|k| (k * 5 + i * 17) as u8)
                .collect();
            let l = FrameLayout {
                pixel_format: PixelFormat::Rgb24,
                width_px: width,
                height_px: height,
                stride_bytes: width * 3,
            };
            let gt = (i != 1).then_some(&g);
            w.write_frame(&NewFrame {
                v4l2_sequence: 40 + i,
                ts_capture_ns: 5_000 + u64::from(i) * 20_000_000,
                layout: l,
                payload: &p,
                ground_truth: gt,
            })
            .unwrap();
            payloads.push(p);
        }
        w.finish().unwrap();
        let out = d.join("export");
        export(&ExportArgs {
            recording: src.clone(),
            out: out.clone(),
        })
        .unwrap();
        assert!(out.join("gt.jsonl").exists() && !partial_path(&out.join("gt.jsonl")).exists());
        info(&InfoArgs {
            recording: src.clone(),
            quick: false,
        })
        .unwrap();
        let back = d.join("back.f2mrec");
        import(&ImportArgs {
            dir: out.clone(),
            calib: out.join("calibration.toml"),
            out: back.clone(),
            fps: None,
            force: false,
        })
        .unwrap();
        let mut r = Reader::open(&back).unwrap();
        assert_eq!(r.frame_count(), 3);
        assert_eq!(r.calibration_toml(), calib);
        let mut buf = Vec::new();
        for i in 0..3u32 {
            let f = r.read_frame(i, &mut buf).unwrap();
            assert_eq!(f.payload, &payloads[i as usize][..]);
            assert_eq!(f.meta.v4l2_sequence, 40 + i);
            assert_eq!(f.meta.ts_capture_ns, 5_000 + u64::from(i) * 20_000_000);
            match (i, f.ground_truth) {
                (1, None) => {}
                (_, Some(got)) => {
                    assert!(got.joints_2d_px[1][0].is_nan());
                    let mut a = got;
                    let mut b = g;
                    a.joints_2d_px[1] = [0.0; 2];
                    b.joints_2d_px[1] = [0.0; 2];
                    assert_eq!(a, b);
                }
                (_, gt) => panic!("frame {i}: ground truth {gt:?}"),
            }
        }
        // A frame of another size is an error naming the file.
        image::save_buffer(
            out.join("frame_999999.png"),
            &[0u8; 3 * 4],
            2,
            2,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
        fs::remove_file(out.join("gt.jsonl")).unwrap();
        let e = import(&ImportArgs {
            dir: out.clone(),
            calib: out.join("calibration.toml"),
            out: d.join("x.f2mrec"),
            fps: Some(25.0),
            force: false,
        })
        .unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains("frame_999999.png") && msg.contains("expected a 6x4 frame"),
            "{msg}"
        );
        // A calibration replay would refuse (NaN focal length) is refused at import, by
        // file, and nothing is written.
        let bad = d.join("bad.toml");
        fs::write(&bad, calib.replace("f_px = 76.0", "f_px = nan")).unwrap();
        let e = import(&ImportArgs {
            dir: out.clone(),
            calib: bad.clone(),
            out: d.join("y.f2mrec"),
            fps: Some(25.0),
            force: false,
        })
        .unwrap_err();
        let msg = format!("{e:#}");
        assert!(msg.contains("bad.toml") && msg.contains("self-contained TOML"), "{msg}");
        assert!(!d.join("y.f2mrec").exists());
        // An existing recording is not replaced without --force, and a failed import
        // with --force leaves it intact (nothing half-written is left either).
        let before = fs::read(&back).unwrap();
        let e = import(&ImportArgs { dir: out.clone(), calib: out.join("calibration.toml"), out: back.clone(), fps: None, force: false })
            .unwrap_err();
        assert!(format!("{e:#}").contains("already exists"), "{e:#}");
        assert!(import(&ImportArgs { dir: out.clone(), calib: bad.clone(), out: back.clone(), fps: None, force: true }).is_err());
        assert_eq!(fs::read(&back).unwrap(), before);
        assert!(!partial_path(&back).exists());
    }
}
