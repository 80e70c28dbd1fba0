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

mod ocamcalib;
mod opencv_yaml;
mod toml_format;

pub use ocamcalib::ocam_lens;
pub use opencv_yaml::opencv_lens;
pub use toml_format::{parse_toml, FORMAT_VERSION};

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
