//! `f2m tables`: build the remap and EPE tables for a calibration and a model (translate
//! time) and write them as table containers (`docs/tables.md`): `remap.f2mt`, and for
//! `epe = sphere` `epe_index.f2mt` + `epe.f2mt`, for `learned2d` `epe.f2mt` (`image` and
//! `none`: no EPE table). The remap covers the model's input view (`fish2mesh.fov_deg`,
//! `fish2mesh.view_rot_deg`, `fish2mesh.view_center_deg`), which `--fov`, `--view-rot-deg`
//! and `--view-center-deg` override.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use f2m_runtime::epe::{self, EpeIndex};
use f2m_runtime::lens::Calibration;
use f2m_runtime::model::meta::{EpeKind, ModelMeta};
use f2m_runtime::remap::RemapTable;
use f2m_runtime::table::Table;

use super::equirect::{parse_fov, parse_size};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Calibration file (TOML, OpenCV YAML or OCamCalib calib_results.txt).
    #[arg(long)]
    pub calib: PathBuf,
    /// The Fish2Mesh ONNX model (metadata: size, FOV, patch, EPE; initializer: the table).
    #[arg(long)]
    pub model: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Equirect size `WxH` (default: the model's `fish2mesh.input_hw`).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Field of view in degrees, `DEG` or `H,V` (default: the model's `fish2mesh.fov_deg`).
    #[arg(long, value_parser = parse_fov)]
    pub fov: Option<(f64, f64)>,
    /// Counter-clockwise turn of the window, 0, 90, 180 or 270 degrees (default: the
    /// model's `fish2mesh.view_rot_deg`, 0 when absent).
    #[arg(long)]
    pub view_rot_deg: Option<u16>,
    /// Centre of the window, `LON,LAT` in degrees (default: the model's
    /// `fish2mesh.view_center_deg`, the optical axis when absent).
    #[arg(long, value_parser = parse_center, allow_hyphen_values = true)]
    pub view_center_deg: Option<(f64, f64)>,
}

fn parse_center(s: &str) -> Result<(f64, f64), String> {
    s.split_once(',')
        .and_then(|(a, b)| Some((a.trim().parse().ok()?, b.trim().parse().ok()?)))
        .ok_or_else(|| format!("expected `LON,LAT` in degrees, found `{s}`"))
}

/// Write via a temporary file and rename, so a reader never maps a half-written table.
fn write_table(dir: &Path, name: &str, bytes: &[u8]) -> anyhow::Result<PathBuf> {
    Table::parse(bytes).with_context(|| format!("checking {name} before writing"))?;
    let path = dir.join(name);
    let tmp = dir.join(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(path)
}

fn describe(path: &Path, bytes: &[u8]) -> anyhow::Result<String> {
    let t = Table::parse(bytes)?;
    let h = t.header();
    Ok(format!(
        "wrote {}: {} {} {}, {} bytes, calibration {:#018x}, model {:#018x}",
        path.display(),
        h.kind.name(),
        h.dtype,
        h.dims,
        bytes.len(),
        h.calibration,
        h.model
    ))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let calib = Calibration::load(&a.calib)
        .with_context(|| format!("loading the calibration {}", a.calib.display()))?;
    let meta = ModelMeta::from_onnx(&a.model)
        .with_context(|| format!("reading the model {}", a.model.display()))?;
    let mut spec = meta.equirect_spec();
    if let Some((w, h)) = a.size {
        if (w, h) != (spec.width_px, spec.height_px) {
            eprintln!(
                "note: --size {w}x{h} differs from the model's input {}x{}",
                spec.width_px, spec.height_px
            );
        }
        spec.width_px = w;
        spec.height_px = h;
    }
    if let Some((fh, fv)) = a.fov {
        spec.fov_h_deg = fh;
        spec.fov_v_deg = fv;
    }
    if let Some(r) = a.view_rot_deg {
        spec.view.rot_ccw_deg = r;
    }
    if let Some((lon, lat)) = a.view_center_deg {
        spec.view.center_lon_deg = lon;
        spec.view.center_lat_deg = lat;
    }
    if spec.view != meta.view || (spec.fov_h_deg, spec.fov_v_deg) != (meta.fov_h_deg, meta.fov_v_deg) {
        eprintln!("note: the view differs from the one the model was trained on (its metadata)");
    }
    let fingerprint = calib.fingerprint();

    // Build everything first, so a failure leaves no partial set of tables behind.
    let table = RemapTable::build(&calib, &spec).context("building the remap table")?;
    let mut files: Vec<(&str, Vec<u8>, String)> = vec![(
        "remap.f2mt",
        table.to_table_bytes(&spec, fingerprint, meta.input_id)?,
        format!(
            "  {} x {} equirect over {} x {} deg, turned {} deg ccw, centred at ({}, {}) deg, from {} x {} ({} lens): {} of {} pixels inside the lens image",
            spec.width_px,
            spec.height_px,
            spec.fov_h_deg,
            spec.fov_v_deg,
            spec.view.rot_ccw_deg,
            spec.view.center_lon_deg,
            spec.view.center_lat_deg,
            calib.width_px,
            calib.height_px,
            calib.lens.model_name(),
            table.valid_count(),
            spec.len()
        ),
    )];
    let epe_spec = epe::EpeSpec {
        equirect: spec,
        ..meta.epe_spec()
    };
    let dim = meta.epe_dim as usize;
    match meta.epe {
        EpeKind::None | EpeKind::Image => {}
        EpeKind::Sphere => {
            if epe_spec.tokens() != meta.tokens() {
                bail!(
                    "--size gives {} tokens of {} px, but the model's epe input has {}",
                    epe_spec.tokens(),
                    meta.patch,
                    meta.tokens()
                );
            }
            let index = EpeIndex::build(&epe_spec).context("building the EPE index")?;
            let mut used = index.index.clone();
            used.sort_unstable();
            used.dedup();
            let note = format!(
                "  {} tokens use {} of {} table rows",
                index.index.len(),
                used.len(),
                epe_spec.rows()
            );
            files.push(("epe_index.f2mt", index.to_table_bytes(meta.input_id)?, note));
            let tensor = index.gather(&meta.epe_table, dim)?;
            files.push((
                "epe.f2mt",
                epe::tensor_table_bytes(&epe_spec, &tensor, dim, meta.input_id)?,
                String::new(),
            ));
        }
        EpeKind::Learned2d => {
            if epe_spec.tokens() != meta.tokens() {
                bail!(
                    "--size changes the token count, but a learned2d table has exactly {} rows",
                    meta.tokens()
                );
            }
            let bytes = epe::tensor_table_bytes(&epe_spec, &meta.epe_table, dim, meta.input_id)?;
            files.push(("epe.f2mt", bytes, "  the learned2d table itself".into()));
        }
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    for (name, bytes, note) in &files {
        let path = write_table(&a.out, name, bytes)?;
        println!("{}", describe(&path, bytes)?);
        if !note.is_empty() {
            println!("{note}");
        }
    }
    match meta.epe {
        EpeKind::None => println!("model epe = none: no EPE tables"),
        EpeKind::Image => println!("model epe = image: the learned image-space tensor is inside the graph, no EPE tables"),
        _ => {}
    }
    Ok(())
}
