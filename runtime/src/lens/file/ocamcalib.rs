//! OCamCalib's `calib_results.txt`.

use super::*;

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
