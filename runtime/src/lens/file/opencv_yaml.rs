//! OpenCV fisheye calibrations (`cv::FileStorage` YAML).

use super::*;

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
