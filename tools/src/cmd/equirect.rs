//! `f2m equirect`: remap a fisheye image (PNG/JPEG) to the model's equirect view as an
//! RGB8 PNG, with the same table and kernel as the device (`runtime::remap`).

use std::path::PathBuf;

use anyhow::{bail, Context};
use f2m_runtime::frame::{FrameLayout, PixelFormat};
use f2m_runtime::lens::Calibration;
use f2m_runtime::remap::{EquirectSpec, RemapTable, Remapper};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Calibration file (TOML, OpenCV YAML or OCamCalib calib_results.txt).
    #[arg(long)]
    pub calib: PathBuf,
    /// Fisheye input image; its size must be the calibration's.
    pub input: PathBuf,
    /// Equirect output image (PNG).
    pub output: PathBuf,
    /// Output size `WxH`.
    #[arg(long, value_parser = parse_size, default_value = "224x224")]
    pub size: (u32, u32),
    /// Field of view in degrees: one value for both axes, or `H,V`.
    #[arg(long, value_parser = parse_fov, default_value = "180")]
    pub fov: (f64, f64),
}

/// `WxH` -> `(W, H)`.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WxH (e.g. 224x224), found `{s}`"))?;
    let p = |v: &str| v.trim().parse::<u32>().ok().filter(|&n| n > 0);
    match (p(w), p(h)) {
        (Some(w), Some(h)) => Ok((w, h)),
        _ => Err(format!("expected WxH with whole numbers > 0, found `{s}`")),
    }
}

/// `DEG` or `H,V` -> `(fov_h, fov_v)` in degrees.
pub fn parse_fov(s: &str) -> Result<(f64, f64), String> {
    let p = |v: &str| v.trim().parse::<f64>().ok().filter(|d| *d > 0.0);
    let r = match s.split_once(',') {
        Some((h, v)) => p(h).zip(p(v)),
        None => p(s).map(|d| (d, d)),
    };
    r.ok_or_else(|| format!("expected degrees `DEG` or `H,V`, found `{s}`"))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let calib = Calibration::load(&a.calib)
        .with_context(|| format!("loading the calibration {}", a.calib.display()))?;
    let img = image::open(&a.input)
        .with_context(|| format!("reading {}", a.input.display()))?
        .to_rgb8();
    if (img.width(), img.height()) != (calib.width_px, calib.height_px) {
        bail!(
            "{}: image size {} x {} does not match the calibration {} ({} x {})",
            a.input.display(),
            img.width(),
            img.height(),
            a.calib.display(),
            calib.width_px,
            calib.height_px
        );
    }
    let spec = EquirectSpec {
        width_px: a.size.0,
        height_px: a.size.1,
        fov_h_deg: a.fov.0,
        fov_v_deg: a.fov.1,
        view: f2m_runtime::remap::View::AXIS,
    };
    let table = RemapTable::build(&calib, &spec).context("building the remap table")?;
    let valid = table.valid_count();
    let layout = FrameLayout {
        pixel_format: PixelFormat::Rgb24,
        width_px: img.width(),
        height_px: img.height(),
        stride_bytes: img.width() * 3,
    };
    let mut remapper = Remapper::new(table, layout)?;
    let mut out = vec![0u8; remapper.rgb8_len()];
    remapper.remap_rgb8(img.as_raw(), &mut out)?;
    let eq = image::RgbImage::from_raw(spec.width_px, spec.height_px, out)
        .context("equirect buffer size")?;
    eq.save(&a.output)
        .with_context(|| format!("writing {}", a.output.display()))?;
    println!(
        "wrote {}: {} x {} equirect over {} x {} deg from {} ({} lens), {} of {} pixels inside the lens image",
        a.output.display(),
        spec.width_px,
        spec.height_px,
        spec.fov_h_deg,
        spec.fov_v_deg,
        a.input.display(),
        calib.lens.model_name(),
        valid,
        spec.len()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_sizes_and_fovs() {
        assert_eq!(parse_size("224x160"), Ok((224, 160)));
        assert!(parse_size("224").is_err() && parse_size("0x4").is_err());
        assert_eq!(parse_fov("190"), Ok((190.0, 190.0)));
        assert_eq!(parse_fov("180,150"), Ok((180.0, 150.0)));
        assert!(parse_fov("-3").is_err());
    }
}
