//! Calibration files (`std`): the project's own TOML format (`docs/calibration.md`), and
//! imports of OpenCV fisheye YAML (as `cv::FileStorage` writes it) and OCamCalib
//! `calib_results.txt`.
//!
//! Every error names the file, the field and what was expected. [`load`] picks the format
//! from the content: `%YAML` first line -> OpenCV, OCamCalib's comment header or a `.txt`
//! name -> OCamCalib, anything else -> TOML. Imported files carry no mount: they get
//! [`Mount::IDENTITY`]; a TOML file can import one and add its mount (`lens.import`).

use std::path::{Path, PathBuf};

use super::yaml::{self, YamlValue};
use super::{Calibration, Equidistant, KannalaBrandt, Lens, LensError, Mount, Ocam};

/// Why a calibration file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}:{line}: {msg}")]
    Syntax {
        file: String,
        line: usize,
        msg: String,
    },
    #[error("{file}: missing field `{field}` (expected {expected})")]
    Missing {
        file: String,
        field: String,
        expected: String,
    },
    #[error("{file}: field `{field}`: expected {expected}, found {found}")]
    Invalid {
        file: String,
        field: String,
        expected: String,
        found: String,
    },
    #[error("{file}: field `{field}`: expected a {expected} matrix, found {found}")]
    MatrixSize {
        file: String,
        field: String,
        expected: String,
        found: String,
    },
    #[error("{file}: field {source}")]
    Lens { file: String, source: LensError },
}

/// Supported calibration file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibFormat {
    Toml,
    OpenCvYaml,
    OcamCalib,
}

impl CalibFormat {
    /// Guess the format from the file name and content.
    pub fn sniff(path: &Path, text: &str) -> CalibFormat {
        let first = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty())
            .unwrap_or("");
        if first.starts_with("%YAML") {
            CalibFormat::OpenCvYaml
        } else if first.starts_with("#polynomial coefficients")
            || path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("txt"))
        {
            CalibFormat::OcamCalib
        } else {
            CalibFormat::Toml
        }
    }
}

fn read(path: &Path) -> Result<String, CalibError> {
    std::fs::read_to_string(path).map_err(|source| CalibError::Io {
        file: path.display().to_string(),
        source,
    })
}

/// Load any supported calibration file.
pub fn load(path: impl AsRef<Path>) -> Result<Calibration, CalibError> {
    let path = path.as_ref();
    let text = read(path)?;
    let file = path.display().to_string();
    match CalibFormat::sniff(path, &text) {
        CalibFormat::Toml => parse_toml(&text, &file, path.parent()),
        CalibFormat::OpenCvYaml => {
            let (w, h, lens) = opencv_lens(&text, &file, None)?;
            calibration(&file, w, h, lens, Mount::IDENTITY)
        }
        CalibFormat::OcamCalib => {
            let (w, h, lens) = ocam_lens(&text, &file, None)?;
            calibration(&file, w, h, lens, Mount::IDENTITY)
        }
    }
}

/// The calibration as a self-contained TOML file of this module's format (`format = 1`,
/// every parameter written with the shortest text that reads back to the same `f64`):
/// what a recording stores when its calibration came from an OpenCV YAML, an OCamCalib
/// file or a TOML that imports one, so the recording replays on its own.
/// `parse_toml(&to_toml(c), ..)` gives the same lens, mount and fingerprint.
pub fn to_toml(c: &Calibration) -> String {
    use core::fmt::Write;
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ");
    let mut out = String::new();
    let _ = writeln!(out, "# Written by f2m (lens::file::to_toml): model {}.", c.lens.model_name());
    let _ = writeln!(out, "format = 1\nwidth_px = {}\nheight_px = {}\n\n[lens]", c.width_px, c.height_px);
    let fov = 2.0 * c.lens.max_theta_rad().to_degrees();
    match &c.lens {
        Lens::Equidistant(l) => {
            let _ = writeln!(
                out,
                "model = \"equidistant\"\nf_px = {:?}\ncx_px = {:?}\ncy_px = {:?}\nfov_deg = {fov:?}",
                l.f_px, l.cx_px, l.cy_px
            );
        }
        Lens::KannalaBrandt(l) => {
            let _ = writeln!(
                out,
                "model = \"kannala_brandt\"\nfx_px = {:?}\nfy_px = {:?}\ncx_px = {:?}\ncy_px = {:?}\nk = [{}]\nfov_deg = {fov:?}",
                l.fx_px,
                l.fy_px,
                l.cx_px,
                l.cy_px,
                list(&l.k)
            );
        }
        Lens::Ocam(l) => {
            // Without `fov_deg` the range is the lens's own (what the image covers); write
            // it only when the calibration narrowed it (the full range is not a valid
            // `fov_deg`: it is the limit itself).
            let own = Ocam::new(&l.ss, &l.invpol, l.xc_row_px, l.yc_col_px, (l.c, l.d, l.e), c.width_px, c.height_px, None)
                .map(|o| o.max_theta_rad);
            let fov_line = match own {
                Ok(t) if t == l.max_theta_rad => String::new(),
                _ => format!("\nfov_deg = {fov:?}"),
            };
            let _ = writeln!(
                out,
                "model = \"ocam\"\nss = [{}]\ninvpol = [{}]\nxc = {:?}\nyc = {:?}\nc = {:?}\nd = {:?}\ne = {:?}{fov_line}",
                list(&l.ss),
                list(&l.invpol),
                l.xc_row_px,
                l.yc_col_px,
                l.c,
                l.d,
                l.e
            );
        }
    }
    let r = c.cam_from_head.rotation.transpose().to_cols_array_2d(); // rows
    let t = c.cam_from_head.translation_m;
    let _ = writeln!(
        out,
        "\n[mount]\nrotation = [[{}], [{}], [{}]]\ntranslation_m = [{:?}, {:?}, {:?}]",
        list(&r[0]),
        list(&r[1]),
        list(&r[2]),
        t.x,
        t.y,
        t.z
    );
    out
}

impl Calibration {
    /// [`load`]: any supported calibration file.
    pub fn load(path: impl AsRef<Path>) -> Result<Calibration, CalibError> {
        load(path)
    }
}

fn calibration(
    file: &str,
    w: u32,
    h: u32,
    lens: Lens,
    mount: Mount,
) -> Result<Calibration, CalibError> {
    Calibration::new(w, h, lens, mount).map_err(|source| CalibError::Lens {
        file: file.into(),
        source,
    })
}

fn lens_err<'r>(
    file: &str,
    rename: &'r dyn Fn(&'static str) -> &'static str,
) -> impl Fn(LensError) -> CalibError + 'r {
    let file = file.to_string();
    move |e| CalibError::Lens {
        file: file.clone(),
        source: e.with_field(rename(e.field())),
    }
}

impl LensError {
    /// The field the error is about.
    pub fn field(&self) -> &'static str {
        match *self {
            LensError::NonFinite { field, .. }
            | LensError::OutOfRange { field, .. }
            | LensError::NonMonotonic { field, .. }
            | LensError::FovPastRange { field, .. }
            | LensError::Coefficients { field, .. } => field,
        }
    }

    /// The same error about another field name (importers use their format's keys).
    pub fn with_field(mut self, name: &'static str) -> LensError {
        match &mut self {
            LensError::NonFinite { field, .. }
            | LensError::OutOfRange { field, .. }
            | LensError::NonMonotonic { field, .. }
            | LensError::FovPastRange { field, .. }
            | LensError::Coefficients { field, .. } => *field = name,
        }
        self
    }
}

// ----------------------------------------------------------------------------------------
// TOML

/// The project's calibration format version.
pub const FORMAT_VERSION: i64 = 1;

struct Toml<'a> {
    file: &'a str,
}

impl Toml<'_> {
    fn missing(&self, field: &str, expected: &str) -> CalibError {
        CalibError::Missing {
            file: self.file.into(),
            field: field.into(),
            expected: expected.into(),
        }
    }

    fn invalid(&self, field: &str, expected: &str, found: &toml::Value) -> CalibError {
        CalibError::Invalid {
            file: self.file.into(),
            field: field.into(),
            expected: expected.into(),
            found: found.to_string(),
        }
    }

    fn f64_opt(&self, t: &toml::Table, prefix: &str, key: &str) -> Result<Option<f64>, CalibError> {
        let field = format!("{prefix}{key}");
        match t.get(key) {
            None => Ok(None),
            Some(toml::Value::Float(x)) => Ok(Some(*x)),
            Some(toml::Value::Integer(i)) => Ok(Some(*i as f64)),
            Some(v) => Err(self.invalid(&field, "a number", v)),
        }
    }

    fn f64(
        &self,
        t: &toml::Table,
        prefix: &str,
        key: &str,
        expected: &str,
    ) -> Result<f64, CalibError> {
        self.f64_opt(t, prefix, key)?
            .ok_or_else(|| self.missing(&format!("{prefix}{key}"), expected))
    }

    fn u32_opt(&self, t: &toml::Table, prefix: &str, key: &str) -> Result<Option<u32>, CalibError> {
        let field = format!("{prefix}{key}");
        match t.get(key) {
            None => Ok(None),
            Some(toml::Value::Integer(i)) => u32::try_from(*i).map(Some).map_err(|_| {
                self.invalid(
                    &field,
                    "a whole number of pixels",
                    &toml::Value::Integer(*i),
                )
            }),
            Some(v) => Err(self.invalid(&field, "a whole number of pixels", v)),
        }
    }

    fn str<'t>(
        &self,
        t: &'t toml::Table,
        prefix: &str,
        key: &str,
        expected: &str,
    ) -> Result<&'t str, CalibError> {
        let field = format!("{prefix}{key}");
        match t.get(key) {
            None => Err(self.missing(&field, expected)),
            Some(toml::Value::String(s)) => Ok(s),
            Some(v) => Err(self.invalid(&field, expected, v)),
        }
    }

    fn f64s(
        &self,
        t: &toml::Table,
        prefix: &str,
        key: &str,
        len: Option<usize>,
        expected: &str,
    ) -> Result<Vec<f64>, CalibError> {
        let field = format!("{prefix}{key}");
        let v = t.get(key).ok_or_else(|| self.missing(&field, expected))?;
        let arr = v
            .as_array()
            .ok_or_else(|| self.invalid(&field, expected, v))?;
        let mut out = Vec::with_capacity(arr.len());
        for x in arr {
            match x {
                toml::Value::Float(f) => out.push(*f),
                toml::Value::Integer(i) => out.push(*i as f64),
                _ => return Err(self.invalid(&field, expected, v)),
            }
        }
        if len.is_some_and(|n| n != out.len()) {
            return Err(self.invalid(&field, expected, v));
        }
        Ok(out)
    }

    fn table<'t>(
        &self,
        t: &'t toml::Table,
        key: &str,
        expected: &str,
    ) -> Result<&'t toml::Table, CalibError> {
        match t.get(key) {
            None => Err(self.missing(key, expected)),
            Some(toml::Value::Table(s)) => Ok(s),
            Some(v) => Err(self.invalid(key, expected, v)),
        }
    }
}

/// Parse the project's TOML calibration; `base` resolves `lens.import` paths.
pub fn parse_toml(text: &str, file: &str, base: Option<&Path>) -> Result<Calibration, CalibError> {
    let root: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].lines().count().max(1))
            .unwrap_or(0);
        CalibError::Syntax {
            file: file.into(),
            line,
            msg: e.message().to_string(),
        }
    })?;
    let t = Toml { file };
    match root.get("format") {
        None => return Err(t.missing("format", "format = 1")),
        Some(toml::Value::Integer(FORMAT_VERSION)) => {}
        Some(v) => return Err(t.invalid("format", "1", v)),
    }
    let width = t.u32_opt(&root, "", "width_px")?;
    let height = t.u32_opt(&root, "", "height_px")?;
    let lens_t = t.table(&root, "lens", "a [lens] table")?;
    let p = "lens.";
    let model = t.str(
        lens_t,
        p,
        "model",
        "\"equidistant\", \"kannala_brandt\", \"ocam\", \"opencv_yaml\" or \"ocamcalib\"",
    )?;
    let fov = t.f64_opt(lens_t, p, "fov_deg")?;
    let need_size = |w: Option<u32>, h: Option<u32>| -> Result<(u32, u32), CalibError> {
        Ok((
            w.ok_or_else(|| t.missing("width_px", "the sensor width in pixels"))?,
            h.ok_or_else(|| t.missing("height_px", "the sensor height in pixels"))?,
        ))
    };
    let keep = |f: &'static str| f;
    let (w, h, lens) = match model {
        "equidistant" => {
            let (w, h) = need_size(width, height)?;
            let f_px = t.f64(lens_t, p, "f_px", "the focal length in pixels per radian")?;
            let cx = t.f64(lens_t, p, "cx_px", "the centre column in pixels")?;
            let cy = t.f64(lens_t, p, "cy_px", "the centre row in pixels")?;
            let fov =
                fov.ok_or_else(|| t.missing("lens.fov_deg", "the full field of view in degrees"))?;
            let l = Equidistant::new(f_px, cx, cy, fov).map_err(lens_err(file, &keep))?;
            (w, h, Lens::Equidistant(l))
        }
        "kannala_brandt" => {
            let (w, h) = need_size(width, height)?;
            let fx = t.f64(lens_t, p, "fx_px", "the horizontal focal length in pixels")?;
            let fy = t.f64(lens_t, p, "fy_px", "the vertical focal length in pixels")?;
            let cx = t.f64(lens_t, p, "cx_px", "the principal point column in pixels")?;
            let cy = t.f64(lens_t, p, "cy_px", "the principal point row in pixels")?;
            let k = t.f64s(
                lens_t,
                p,
                "k",
                Some(4),
                "an array of 4 numbers [k1, k2, k3, k4]",
            )?;
            let k = [k[0], k[1], k[2], k[3]];
            let l = match fov {
                Some(fov) => KannalaBrandt::new(fx, fy, cx, cy, k, fov),
                None => KannalaBrandt::covering_image(fx, fy, cx, cy, k, w, h),
            }
            .map_err(lens_err(file, &keep))?;
            (w, h, Lens::KannalaBrandt(l))
        }
        "ocam" => {
            let (w, h) = need_size(width, height)?;
            let ss = t.f64s(
                lens_t,
                p,
                "ss",
                None,
                "an array of numbers (OCamCalib's ss, lowest order first)",
            )?;
            let invpol = t.f64s(
                lens_t,
                p,
                "invpol",
                None,
                "an array of numbers (OCamCalib's invpol, lowest order first)",
            )?;
            let xc = t.f64(lens_t, p, "xc", "OCamCalib's centre row (0-based)")?;
            let yc = t.f64(lens_t, p, "yc", "OCamCalib's centre column (0-based)")?;
            let c = t.f64(lens_t, p, "c", "OCamCalib's affine parameter c")?;
            let d = t.f64(lens_t, p, "d", "OCamCalib's affine parameter d")?;
            let e = t.f64(lens_t, p, "e", "OCamCalib's affine parameter e")?;
            let l = Ocam::new(&ss, &invpol, xc, yc, (c, d, e), w, h, fov)
                .map_err(lens_err(file, &keep))?;
            (w, h, Lens::Ocam(l))
        }
        "opencv_yaml" | "ocamcalib" => {
            let rel = t.str(
                lens_t,
                p,
                "import",
                "the path of the imported file, relative to this file",
            )?;
            let path: PathBuf = base
                .map(|b| b.join(rel))
                .unwrap_or_else(|| PathBuf::from(rel));
            let text = read(&path)?;
            let ifile = path.display().to_string();
            let (iw, ih, lens) = if model == "opencv_yaml" {
                opencv_lens(&text, &ifile, fov)?
            } else {
                ocam_lens(&text, &ifile, fov)?
            };
            for (field, mine, theirs) in [("width_px", width, iw), ("height_px", height, ih)] {
                if let Some(m) = mine.filter(|&m| m != theirs) {
                    return Err(CalibError::Invalid {
                        file: file.into(),
                        field: field.into(),
                        expected: format!("{theirs} (the imported file's image size)"),
                        found: m.to_string(),
                    });
                }
            }
            (iw, ih, lens)
        }
        other => {
            return Err(t.invalid(
                "lens.model",
                "\"equidistant\", \"kannala_brandt\", \"ocam\", \"opencv_yaml\" or \"ocamcalib\"",
                &toml::Value::String(other.into()),
            ))
        }
    };
    let mount_t = t.table(&root, "mount", "a [mount] table (cam_from_head)")?;
    let translation = t.f64s(
        mount_t,
        "mount.",
        "translation_m",
        Some(3),
        "an array of 3 numbers in metres",
    )?;
    let translation = [translation[0], translation[1], translation[2]];
    let mount = match (mount_t.get("rotation"), mount_t.get("rotation_xyzw")) {
        (Some(v), None) => {
            let expected =
                "3 rows of 3 numbers [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]";
            let rows = v
                .as_array()
                .filter(|a| a.len() == 3)
                .ok_or_else(|| t.invalid("mount.rotation", expected, v))?;
            let mut m = [[0.0; 3]; 3];
            for (i, row) in rows.iter().enumerate() {
                let r = row
                    .as_array()
                    .filter(|a| a.len() == 3)
                    .ok_or_else(|| t.invalid("mount.rotation", expected, v))?;
                for (j, x) in r.iter().enumerate() {
                    m[i][j] = match x {
                        toml::Value::Float(f) => *f,
                        toml::Value::Integer(n) => *n as f64,
                        _ => return Err(t.invalid("mount.rotation", expected, v)),
                    };
                }
            }
            Mount::from_rows(m, translation).map_err(lens_err(file, &keep))?
        }
        (None, Some(_)) => {
            let q = t.f64s(
                mount_t,
                "mount.",
                "rotation_xyzw",
                Some(4),
                "an array of 4 numbers [x, y, z, w]",
            )?;
            Mount::from_quat_xyzw([q[0], q[1], q[2], q[3]], translation)
                .map_err(lens_err(file, &keep))?
        }
        (None, None) => {
            return Err(t.missing("mount.rotation", "a 3x3 rotation or mount.rotation_xyzw"))
        }
        (Some(_), Some(v)) => {
            return Err(t.invalid(
                "mount.rotation_xyzw",
                "only one of mount.rotation and mount.rotation_xyzw",
                v,
            ))
        }
    };
    calibration(file, w, h, lens, mount)
}

// ----------------------------------------------------------------------------------------
// OpenCV fisheye YAML

fn yaml_field(f: &'static str) -> &'static str {
    match f {
        "lens.k" => "distortion_coefficients",
        "lens.fx_px" | "lens.fy_px" | "lens.cx_px" | "lens.cy_px" => "camera_matrix",
        other => other,
    }
}

/// Image size and lens from an OpenCV fisheye calibration written by `cv::FileStorage`
/// (`image_width`, `image_height`, `camera_matrix` or `K`, `distortion_coefficients` or
/// `D`; optional `fov_deg`, this project's extension). `fov_deg` overrides the file's.
pub fn opencv_lens(
    text: &str,
    file: &str,
    fov_deg: Option<f64>,
) -> Result<(u32, u32, Lens), CalibError> {
    let doc = yaml::parse(text).map_err(|(line, msg)| CalibError::Syntax {
        file: file.into(),
        line,
        msg,
    })?;
    let find = |names: &[&str]| doc.iter().find(|(k, _, _)| names.contains(&k.as_str()));
    let missing = |field: &str, expected: &str| CalibError::Missing {
        file: file.into(),
        field: field.into(),
        expected: expected.into(),
    };
    let scalar_u32 = |field: &str| -> Result<u32, CalibError> {
        match find(&[field]) {
            None => Err(missing(field, "the image size in pixels")),
            Some((_, _, YamlValue::Scalar(s))) => {
                s.parse::<u32>().map_err(|_| CalibError::Invalid {
                    file: file.into(),
                    field: field.into(),
                    expected: "a whole number of pixels".into(),
                    found: s.clone(),
                })
            }
            Some((_, _, other)) => Err(CalibError::Invalid {
                file: file.into(),
                field: field.into(),
                expected: "a whole number of pixels".into(),
                found: other.describe(),
            }),
        }
    };
    let w = scalar_u32("image_width")?;
    let h = scalar_u32("image_height")?;
    let matrix =
        |names: &[&str], expected: &str| -> Result<(String, usize, usize, Vec<f64>), CalibError> {
            match find(names) {
                None => Err(missing(
                    &names.join("` or `"),
                    &format!("a {expected} !!opencv-matrix"),
                )),
                Some((
                    k,
                    _,
                    YamlValue::Matrix {
                        rows, cols, data, ..
                    },
                )) => {
                    if data.len() != rows * cols {
                        return Err(CalibError::MatrixSize {
                            file: file.into(),
                            field: k.clone(),
                            expected: format!("{rows}x{cols} ({} values)", rows * cols),
                            found: format!("{} values in data", data.len()),
                        });
                    }
                    if let Some(bad) = data.iter().find(|x| !x.is_finite()) {
                        return Err(CalibError::Invalid {
                            file: file.into(),
                            field: k.clone(),
                            expected: "finite numbers".into(),
                            found: bad.to_string(),
                        });
                    }
                    Ok((k.clone(), *rows, *cols, data.clone()))
                }
                Some((k, _, other)) => Err(CalibError::Invalid {
                    file: file.into(),
                    field: k.clone(),
                    expected: format!("a {expected} !!opencv-matrix"),
                    found: other.describe(),
                }),
            }
        };
    let (kname, kr, kc, kd) = matrix(&["camera_matrix", "K"], "3x3")?;
    if (kr, kc) != (3, 3) {
        return Err(CalibError::MatrixSize {
            file: file.into(),
            field: kname,
            expected: "3x3".into(),
            found: format!("{kr}x{kc}"),
        });
    }
    for (idx, want, what) in [
        (1, 0.0, "0 (fisheye skew alpha = 0)"),
        (3, 0.0, "0"),
        (6, 0.0, "0"),
        (7, 0.0, "0"),
        (8, 1.0, "1"),
    ] {
        if kd[idx] != want {
            return Err(CalibError::Invalid {
                file: file.into(),
                field: format!("{kname}[{}][{}]", idx / 3, idx % 3),
                expected: what.into(),
                found: kd[idx].to_string(),
            });
        }
    }
    let (dname, dr, dc, dd) = matrix(&["distortion_coefficients", "D"], "4x1")?;
    if !((dr, dc) == (4, 1) || (dr, dc) == (1, 4)) {
        return Err(CalibError::MatrixSize {
            file: file.into(),
            field: dname,
            expected: "4x1 or 1x4 (fisheye k1..k4)".into(),
            found: format!("{dr}x{dc}"),
        });
    }
    let fov = match fov_deg {
        Some(f) => Some(f),
        None => match find(&["fov_deg"]) {
            None => None,
            Some((_, _, YamlValue::Scalar(s))) => {
                Some(s.parse::<f64>().map_err(|_| CalibError::Invalid {
                    file: file.into(),
                    field: "fov_deg".into(),
                    expected: "a number of degrees".into(),
                    found: s.clone(),
                })?)
            }
            Some((_, _, other)) => {
                return Err(CalibError::Invalid {
                    file: file.into(),
                    field: "fov_deg".into(),
                    expected: "a number of degrees".into(),
                    found: other.describe(),
                })
            }
        },
    };
    let k = [dd[0], dd[1], dd[2], dd[3]];
    let (fx, fy, cx, cy) = (kd[0], kd[4], kd[2] + 0.5, kd[5] + 0.5);
    let lens = match fov {
        Some(fov) => KannalaBrandt::new(fx, fy, cx, cy, k, fov),
        None => KannalaBrandt::covering_image(fx, fy, cx, cy, k, w, h),
    }
    .map_err(lens_err(file, &yaml_field))?;
    Ok((w, h, Lens::KannalaBrandt(lens)))
}

// ----------------------------------------------------------------------------------------
// OCamCalib calib_results.txt

const OCAM_FIELDS: [(&str, &str); 5] = [
    (
        "ss",
        "a line \"N a0 a1 ... a(N-1)\": the DIRECT polynomial (cam2world)",
    ),
    (
        "invpol",
        "a line \"N p0 p1 ... p(N-1)\": the inverse polynomial (world2cam)",
    ),
    ("center", "a line \"xc yc\": the centre row and column"),
    ("affine", "a line \"c d e\": the affine parameters"),
    ("image size", "a line \"height width\""),
];

fn ocam_field(f: &'static str) -> &'static str {
    match f {
        "lens.ss" => "ss",
        "lens.invpol" => "invpol",
        "lens.xc" | "lens.yc" => "center",
        "lens.c" | "lens.d" | "lens.e" => "affine",
        other => other,
    }
}

/// Image size and lens from OCamCalib's `calib_results.txt`.
pub fn ocam_lens(
    text: &str,
    file: &str,
    fov_deg: Option<f64>,
) -> Result<(u32, u32, Lens), CalibError> {
    let mut lines: Vec<(usize, Vec<f64>)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let field = OCAM_FIELDS
            .get(lines.len())
            .map(|f| f.0)
            .unwrap_or("(end of file)");
        let mut nums = Vec::new();
        for tok in l.split_whitespace() {
            let x: f64 = tok.parse().map_err(|_| CalibError::Syntax {
                file: file.into(),
                line: i + 1,
                msg: format!("field `{field}`: expected a number, found `{tok}`"),
            })?;
            if !x.is_finite() {
                return Err(CalibError::Invalid {
                    file: file.into(),
                    field: field.into(),
                    expected: "finite numbers".into(),
                    found: tok.into(),
                });
            }
            nums.push(x);
        }
        lines.push((i + 1, nums));
    }
    if lines.len() > OCAM_FIELDS.len() {
        return Err(CalibError::Syntax {
            file: file.into(),
            line: lines[OCAM_FIELDS.len()].0,
            msg: "expected the end of the file after the image size".into(),
        });
    }
    if let Some((field, expected)) = OCAM_FIELDS.get(lines.len()) {
        return Err(CalibError::Missing {
            file: file.into(),
            field: (*field).into(),
            expected: (*expected).into(),
        });
    }
    let invalid = |field: &str, expected: &str, found: &[f64]| CalibError::Invalid {
        file: file.into(),
        field: field.into(),
        expected: expected.into(),
        found: format!("{found:?}"),
    };
    let poly = |idx: usize| -> Result<Vec<f64>, CalibError> {
        let (name, expected) = OCAM_FIELDS[idx];
        let v = &lines[idx].1;
        let n = v.first().copied().unwrap_or(-1.0);
        if n < 1.0 || n.fract() != 0.0 || v.len() != n as usize + 1 {
            return Err(invalid(
                name,
                &format!("{expected}, with N equal to the number of coefficients that follow"),
                v,
            ));
        }
        Ok(v[1..].to_vec())
    };
    let ss = poly(0)?;
    let invpol = poly(1)?;
    let fixed = |idx: usize, n: usize| -> Result<&[f64], CalibError> {
        let (name, expected) = OCAM_FIELDS[idx];
        let v = &lines[idx].1;
        if v.len() != n {
            return Err(invalid(name, expected, v));
        }
        Ok(v)
    };
    let centre = fixed(2, 2)?;
    let affine = fixed(3, 3)?;
    let size = fixed(4, 2)?;
    let px =
        |x: f64| (x >= 1.0 && x.fract() == 0.0 && x <= f64::from(u32::MAX)).then_some(x as u32);
    let (Some(h), Some(w)) = (px(size[0]), px(size[1])) else {
        return Err(invalid(
            "image size",
            "two whole numbers of pixels \"height width\"",
            size,
        ));
    };
    let lens = Ocam::new(
        &ss,
        &invpol,
        centre[0],
        centre[1],
        (affine[0], affine[1], affine[2]),
        w,
        h,
        fov_deg,
    )
    .map_err(lens_err(file, &ocam_field))?;
    Ok((w, h, Lens::Ocam(lens)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT: &str = r#"
format = 1
width_px = 256
height_px = 256
[lens]
model = "equidistant"
f_px = 76.0
cx_px = 128
cy_px = 128.0
fov_deg = 190.0
[mount]
rotation = [[-1, 0, 0], [0, 0, -1], [0, -1, 0]]
translation_m = [0.0, 0.1, 0.02]
"#;

    #[test]
    fn toml_round_trip() {
        let c = parse_toml(DEFAULT, "t.toml", None).unwrap();
        assert_eq!((c.width_px, c.height_px), (256, 256));
        assert!((c.lens.max_theta_rad() - 95f64.to_radians()).abs() < 1e-12);
        let p = c.cam_from_head.rotation * glam::DVec3::new(0.0, -1.0, 0.0);
        assert!(
            (p - glam::DVec3::Z).length() < 1e-12,
            "head down is the optical axis"
        );
    }

    #[test]
    fn toml_errors_name_the_field() {
        let e = parse_toml(&DEFAULT.replace("f_px = 76.0\n", ""), "t.toml", None).unwrap_err();
        assert!(
            e.to_string().contains("t.toml") && e.to_string().contains("lens.f_px"),
            "{e}"
        );
        let e = parse_toml(
            &DEFAULT.replace("fov_deg = 190.0", "fov_deg = 400.0"),
            "t.toml",
            None,
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("lens.fov_deg") && e.to_string().contains("360"),
            "{e}"
        );
        let e = parse_toml(
            &DEFAULT.replace("[0, -1, 0]]", "[0, -1, 0.5]]"),
            "t.toml",
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("mount.rotation"), "{e}");
        let e =
            parse_toml(&DEFAULT.replace("format = 1", "format = 2"), "t.toml", None).unwrap_err();
        assert!(
            e.to_string().contains("format") && e.to_string().contains("expected 1"),
            "{e}"
        );
        let e = parse_toml("format = 1\n[lens\n", "t.toml", None).unwrap_err();
        assert!(matches!(e, CalibError::Syntax { line: 2, .. }), "{e}");
    }

    const OCAM: &str = "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). These are used by cam2world

5 -3.200000e+02 0.000000e+00 1.100000e-03 -4.000000e-07 6.000000e-10 

#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB). These are used by world2cam

2 400.0 200.0 

#center: \"row\" and \"column\", starting from 0 (C convention)

511.5 639.5

#affine parameters \"c\", \"d\", \"e\"

1.000000 0.000000 0.000000

#image size: \"height\" and \"width\"

1024 1280
";

    #[test]
    fn ocam_parse_and_errors() {
        let (w, h, lens) = ocam_lens(OCAM, "c.txt", None).unwrap();
        assert_eq!((w, h), (1280, 1024));
        assert_eq!(lens.model_name(), "ocam");
        let e = ocam_lens(&OCAM.replace("5 -3.2", "6 -3.2"), "c.txt", None).unwrap_err();
        assert!(
            e.to_string().contains("c.txt") && e.to_string().contains("`ss`"),
            "{e}"
        );
        let e = ocam_lens(&OCAM.replace("1024 1280", ""), "c.txt", None).unwrap_err();
        assert!(
            matches!(&e, CalibError::Missing { field, .. } if field == "image size"),
            "{e}"
        );
        let e = ocam_lens(&OCAM.replace("1.100000e-03", "-3.0e-03"), "c.txt", None).unwrap_err();
        assert!(
            e.to_string().contains("ss") && e.to_string().contains("monoton"),
            "{e}"
        );
        let e = ocam_lens(OCAM, "c.txt", Some(300.0)).unwrap_err();
        assert!(e.to_string().contains("fov_deg"), "{e}");
    }

    const YAML: &str = "%YAML:1.0
---
image_width: 1280
image_height: 1024
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 3.5e+02, 0., 6.395e+02, 0., 3.51e+02,
       5.115e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 4
   cols: 1
   dt: d
   data: [ 1.2e-02, -3.0e-03, 4.0e-04, -1.0e-05 ]
";

    #[test]
    fn yaml_parse_and_errors() {
        let (w, h, lens) = opencv_lens(YAML, "k.yaml", None).unwrap();
        assert_eq!((w, h), (1280, 1024));
        let Lens::KannalaBrandt(kb) = &lens else {
            panic!()
        };
        assert_eq!((kb.cx_px, kb.cy_px), (640.0, 512.0));
        assert_eq!(kb.k, [1.2e-2, -3.0e-3, 4.0e-4, -1.0e-5]);
        let e = opencv_lens(&YAML.replace("rows: 4", "rows: 5"), "k.yaml", None).unwrap_err();
        assert!(e.to_string().contains("distortion_coefficients"), "{e}");
        let e = opencv_lens(&YAML.replace("cols: 3", "cols: 2"), "k.yaml", None).unwrap_err();
        assert!(e.to_string().contains("camera_matrix"), "{e}");
        let e = opencv_lens(&YAML.replace("image_height: 1024\n", ""), "k.yaml", None).unwrap_err();
        assert!(e.to_string().contains("image_height"), "{e}");
        let e = opencv_lens(
            &YAML.replace("3.5e+02, 0.,", "3.5e+02, 2.,"),
            "k.yaml",
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("camera_matrix[0][1]"), "{e}");
        let e =
            opencv_lens(&YAML.replace("1.2e-02", "-4.0e-01"), "k.yaml", Some(190.0)).unwrap_err();
        assert!(
            e.to_string().contains("distortion_coefficients") && e.to_string().contains("monoton"),
            "{e}"
        );
        let e = opencv_lens(&YAML.replace("1.2e-02", ".nan"), "k.yaml", None).unwrap_err();
        assert!(e.to_string().contains("distortion_coefficients"), "{e}");
    }
}
