//! The project's own TOML calibration format (`docs/calibration.md`).

use super::*;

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
    let (w, h, lens) = t.lens(&root, (width, height), base)?;
    let mount = t.mount(&root)?;
    calibration(file, w, h, lens, mount)
}

/// Errors of the lens constructors keep the TOML's field names.
fn keep(f: &'static str) -> &'static str {
    f
}

/// The lens models a `[lens]` table may name.
const LENS_MODELS: &str = "\"equidistant\", \"kannala_brandt\", \"ocam\", \"opencv_yaml\" or \"ocamcalib\"";

impl Toml<'_> {
    /// The sensor size, which the lens models given inline need.
    fn need_size(&self, (w, h): (Option<u32>, Option<u32>)) -> Result<(u32, u32), CalibError> {
        Ok((
            w.ok_or_else(|| self.missing("width_px", "the sensor width in pixels"))?,
            h.ok_or_else(|| self.missing("height_px", "the sensor height in pixels"))?,
        ))
    }

    /// The `[lens]` table: the image size and the lens.
    fn lens(
        &self,
        root: &toml::Table,
        size: (Option<u32>, Option<u32>),
        base: Option<&Path>,
    ) -> Result<(u32, u32, Lens), CalibError> {
        let lens_t = self.table(root, "lens", "a [lens] table")?;
        let model = self.str(lens_t, "lens.", "model", LENS_MODELS)?;
        let fov = self.f64_opt(lens_t, "lens.", "fov_deg")?;
        match model {
            "equidistant" => self.equidistant(lens_t, size, fov),
            "kannala_brandt" => self.kannala_brandt(lens_t, size, fov),
            "ocam" => self.ocam(lens_t, size, fov),
            "opencv_yaml" | "ocamcalib" => self.import(lens_t, model, size, fov, base),
            other => Err(self.invalid("lens.model", LENS_MODELS, &toml::Value::String(other.into()))),
        }
    }

    fn equidistant(&self, lens_t: &toml::Table, size: (Option<u32>, Option<u32>), fov: Option<f64>) -> Result<(u32, u32, Lens), CalibError> {
        let (t, p) = (self, "lens.");
        let (w, h) = t.need_size(size)?;
        let f_px = t.f64(lens_t, p, "f_px", "the focal length in pixels per radian")?;
        let cx = t.f64(lens_t, p, "cx_px", "the centre column in pixels")?;
        let cy = t.f64(lens_t, p, "cy_px", "the centre row in pixels")?;
        let fov = fov.ok_or_else(|| t.missing("lens.fov_deg", "the full field of view in degrees"))?;
        let l = Equidistant::new(f_px, cx, cy, fov).map_err(lens_err(t.file, &keep))?;
        Ok((w, h, Lens::Equidistant(l)))
    }

    fn kannala_brandt(&self, lens_t: &toml::Table, size: (Option<u32>, Option<u32>), fov: Option<f64>) -> Result<(u32, u32, Lens), CalibError> {
        let (t, p) = (self, "lens.");
        let (w, h) = t.need_size(size)?;
        let fx = t.f64(lens_t, p, "fx_px", "the horizontal focal length in pixels")?;
        let fy = t.f64(lens_t, p, "fy_px", "the vertical focal length in pixels")?;
        let cx = t.f64(lens_t, p, "cx_px", "the principal point column in pixels")?;
        let cy = t.f64(lens_t, p, "cy_px", "the principal point row in pixels")?;
        let k = t.f64s(lens_t, p, "k", Some(4), "an array of 4 numbers [k1, k2, k3, k4]")?;
        let k = [k[0], k[1], k[2], k[3]];
        let l = match fov {
            Some(fov) => KannalaBrandt::new(fx, fy, cx, cy, k, fov),
            None => KannalaBrandt::covering_image(fx, fy, cx, cy, k, w, h),
        }
        .map_err(lens_err(t.file, &keep))?;
        Ok((w, h, Lens::KannalaBrandt(l)))
    }

    fn ocam(&self, lens_t: &toml::Table, size: (Option<u32>, Option<u32>), fov: Option<f64>) -> Result<(u32, u32, Lens), CalibError> {
        let (t, p) = (self, "lens.");
        let (w, h) = t.need_size(size)?;
        let ss = t.f64s(lens_t, p, "ss", None, "an array of numbers (OCamCalib's ss, lowest order first)")?;
        let invpol = t.f64s(lens_t, p, "invpol", None, "an array of numbers (OCamCalib's invpol, lowest order first)")?;
        let xc = t.f64(lens_t, p, "xc", "OCamCalib's centre row (0-based)")?;
        let yc = t.f64(lens_t, p, "yc", "OCamCalib's centre column (0-based)")?;
        let c = t.f64(lens_t, p, "c", "OCamCalib's affine parameter c")?;
        let d = t.f64(lens_t, p, "d", "OCamCalib's affine parameter d")?;
        let e = t.f64(lens_t, p, "e", "OCamCalib's affine parameter e")?;
        let l = Ocam::new(&ss, &invpol, xc, yc, (c, d, e), w, h, fov).map_err(lens_err(t.file, &keep))?;
        Ok((w, h, Lens::Ocam(l)))
    }

    /// `model = "opencv_yaml"` / `"ocamcalib"`: the lens from the file `lens.import`
    /// (relative to `base`); a size given here must be the imported file's.
    fn import(
        &self,
        lens_t: &toml::Table,
        model: &str,
        (width, height): (Option<u32>, Option<u32>),
        fov: Option<f64>,
        base: Option<&Path>,
    ) -> Result<(u32, u32, Lens), CalibError> {
        let rel = self.str(lens_t, "lens.", "import", "the path of the imported file, relative to this file")?;
        let path: PathBuf = base.map(|b| b.join(rel)).unwrap_or_else(|| PathBuf::from(rel));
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
                    file: self.file.into(),
                    field: field.into(),
                    expected: format!("{theirs} (the imported file's image size)"),
                    found: m.to_string(),
                });
            }
        }
        Ok((iw, ih, lens))
    }

    /// The `[mount]` table: `cam_from_head` as a 3x3 rotation or a quaternion, and a
    /// translation.
    fn mount(&self, root: &toml::Table) -> Result<Mount, CalibError> {
        let t = self;
        let mount_t = t.table(root, "mount", "a [mount] table (cam_from_head)")?;
        let translation = t.f64s(mount_t, "mount.", "translation_m", Some(3), "an array of 3 numbers in metres")?;
        let translation = [translation[0], translation[1], translation[2]];
        match (mount_t.get("rotation"), mount_t.get("rotation_xyzw")) {
            (Some(v), None) => {
                let expected = "3 rows of 3 numbers [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]";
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
                Mount::from_rows(m, translation).map_err(lens_err(t.file, &keep))
            }
            (None, Some(_)) => {
                let q = t.f64s(mount_t, "mount.", "rotation_xyzw", Some(4), "an array of 4 numbers [x, y, z, w]")?;
                Mount::from_quat_xyzw([q[0], q[1], q[2], q[3]], translation).map_err(lens_err(t.file, &keep))
            }
            (None, None) => Err(t.missing("mount.rotation", "a 3x3 rotation or mount.rotation_xyzw")),
            (Some(_), Some(v)) => Err(t.invalid(
                "mount.rotation_xyzw",
                "only one of mount.rotation and mount.rotation_xyzw",
                v,
            )),
        }
    }
}
