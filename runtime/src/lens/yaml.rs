//! The subset of YAML that OpenCV's `cv::FileStorage` writes for a calibration: a
//! `%YAML:1.0` header, an optional `---`, top-level `key: scalar` pairs, and
//! `key: !!opencv-matrix` blocks with indented `rows`, `cols`, `dt` and a flow sequence
//! `data: [ ... ]` that may span lines. Other indented blocks are skipped; comments (`#`)
//! are ignored. OpenCV's `.nan` / `.inf` spellings are read as numbers (and then rejected
//! as non-finite by the importer).

/// One top-level value.
#[derive(Debug, Clone, PartialEq)]
pub enum YamlValue {
    Scalar(String),
    Matrix {
        rows: usize,
        cols: usize,
        dt: String,
        data: Vec<f64>,
    },
    /// A flow sequence or a nested block the importer does not read.
    Other(String),
}

impl YamlValue {
    pub fn describe(&self) -> String {
        match self {
            YamlValue::Scalar(s) => format!("the scalar `{s}`"),
            YamlValue::Matrix { rows, cols, .. } => format!("a {rows}x{cols} matrix"),
            YamlValue::Other(s) => format!("`{s}`"),
        }
    }
}

fn strip_comment(line: &str) -> &str {
    // '#' starts a comment outside quotes (OpenCV never quotes numbers).
    let mut in_quote = false;
    for (i, ch) in line.char_indices() {
        match ch {
            '"' => in_quote = !in_quote,
            '#' if !in_quote => return &line[..i],
            _ => {}
        }
    }
    line
}

fn number(tok: &str) -> Option<f64> {
    let t = tok.trim();
    match t.to_ascii_lowercase().as_str() {
        ".nan" => Some(f64::NAN),
        ".inf" | "+.inf" => Some(f64::INFINITY),
        "-.inf" => Some(f64::NEG_INFINITY),
        _ => t.parse().ok(),
    }
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    if s.len() >= 2
        && (s.starts_with('"') && s.ends_with('"') || s.starts_with('\'') && s.ends_with('\''))
    {
        s[1..s.len() - 1].to_string()
    } else {
        s.to_string()
    }
}

/// One top-level entry: key, 1-based line, value.
pub type Entry = (String, usize, YamlValue);

/// Parse; errors are `(line, message)` (1-based line).
pub fn parse(text: &str) -> Result<Vec<Entry>, (usize, String)> {
    let lines: Vec<&str> = text.lines().collect();
    let first = lines.iter().position(|l| !l.trim().is_empty()).unwrap_or(0);
    if !lines
        .get(first)
        .is_some_and(|l| l.trim_start().starts_with("%YAML"))
    {
        return Err((
            first + 1,
            "expected the `%YAML:1.0` header that cv::FileStorage writes".into(),
        ));
    }
    let mut out = Vec::new();
    let mut i = first + 1;
    while i < lines.len() {
        let raw = strip_comment(lines[i]);
        let lineno = i + 1;
        i += 1;
        let t = raw.trim_end();
        if t.trim().is_empty() || t.trim() == "---" || t.trim() == "..." {
            continue;
        }
        if t.starts_with(' ') || t.starts_with('\t') {
            return Err((lineno, format!("unexpected indented line `{}`", t.trim())));
        }
        let Some((key, rest)) = t.split_once(':') else {
            return Err((lineno, format!("expected `key: value`, found `{t}`")));
        };
        let key = key.trim().to_string();
        let rest = rest.trim();
        // The indented block that follows, if any.
        let mut block = Vec::new();
        while i < lines.len() {
            let l = strip_comment(lines[i]);
            if l.trim().is_empty() {
                i += 1;
                continue;
            }
            if l.starts_with(' ') || l.starts_with('\t') {
                block.push((i + 1, l.trim().to_string()));
                i += 1;
            } else {
                break;
            }
        }
        let value = if rest.starts_with("!!opencv-matrix") {
            matrix(&key, lineno, &block)?
        } else if rest.is_empty() {
            YamlValue::Other(format!("a nested block of {} lines", block.len()))
        } else if rest.starts_with('[') || rest.starts_with('{') {
            let mut s = rest.to_string();
            for (_, b) in &block {
                s.push(' ');
                s.push_str(b);
            }
            YamlValue::Other(s)
        } else {
            if let Some((l, _)) = block.first() {
                return Err((
                    *l,
                    format!("`{key}`: unexpected indented line after a scalar"),
                ));
            }
            YamlValue::Scalar(unquote(rest))
        };
        out.push((key, lineno, value));
    }
    Ok(out)
}

fn matrix(key: &str, line: usize, block: &[(usize, String)]) -> Result<YamlValue, (usize, String)> {
    let (mut rows, mut cols, mut dt, mut data) = (None, None, None, None);
    let mut j = 0;
    while j < block.len() {
        let (l, text) = &block[j];
        j += 1;
        let Some((k, v)) = text.split_once(':') else {
            return Err((
                *l,
                format!("`{key}`: expected `rows`, `cols`, `dt` or `data`, found `{text}`"),
            ));
        };
        let v = v.trim();
        match k.trim() {
            "rows" | "cols" => {
                let n: usize = v.parse().map_err(|_| {
                    (
                        *l,
                        format!("`{key}.{}`: expected a whole number, found `{v}`", k.trim()),
                    )
                })?;
                if k.trim() == "rows" {
                    rows = Some(n);
                } else {
                    cols = Some(n);
                }
            }
            "dt" => dt = Some(unquote(v)),
            "data" => {
                let mut s = v.to_string();
                while !s.contains(']') && j < block.len() {
                    s.push(' ');
                    s.push_str(&block[j].1);
                    j += 1;
                }
                let inner = s
                    .trim()
                    .strip_prefix('[')
                    .and_then(|x| x.trim_end().strip_suffix(']'))
                    .ok_or_else(|| {
                        (
                            *l,
                            format!("`{key}.data`: expected a sequence `[ a, b, ... ]`"),
                        )
                    })?;
                let mut vals = Vec::new();
                for tok in inner.split(',').map(str::trim).filter(|t| !t.is_empty()) {
                    vals.push(number(tok).ok_or_else(|| {
                        (
                            *l,
                            format!("`{key}.data`: expected a number, found `{tok}`"),
                        )
                    })?);
                }
                data = Some(vals);
            }
            _ => {}
        }
    }
    let missing = |f: &str| (line, format!("`{key}`: the !!opencv-matrix has no `{f}`"));
    Ok(YamlValue::Matrix {
        rows: rows.ok_or_else(|| missing("rows"))?,
        cols: cols.ok_or_else(|| missing("cols"))?,
        dt: dt.ok_or_else(|| missing("dt"))?,
        data: data.ok_or_else(|| missing("data"))?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_what_filestorage_writes() {
        let doc = parse(
            "%YAML:1.0\n---\nimage_width: 640\nname: \"cam # 1\"\nK: !!opencv-matrix\n   rows: 1\n   cols: 3\n   dt: d\n   data: [ 1., -2.5e+01,\n       .Nan ]\nsizes: [ 1, 2 ]\n",
        )
        .unwrap();
        assert_eq!(
            doc[0],
            ("image_width".into(), 3, YamlValue::Scalar("640".into()))
        );
        assert_eq!(doc[1].2, YamlValue::Scalar("cam # 1".into()));
        let YamlValue::Matrix {
            rows, cols, data, ..
        } = &doc[2].2
        else {
            panic!()
        };
        assert_eq!((*rows, *cols, data[0], data[1]), (1, 3, 1.0, -25.0));
        assert!(data[2].is_nan());
        assert!(matches!(doc[3].2, YamlValue::Other(_)));
    }

    #[test]
    fn rejects_other_documents() {
        assert_eq!(parse("a: 1\n").unwrap_err().0, 1);
        assert_eq!(
            parse("%YAML:1.0\nK: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n")
                .unwrap_err()
                .0,
            2
        );
        assert!(parse(
            "%YAML:1.0\nK: !!opencv-matrix\n  rows: 1\n  cols: 1\n  dt: d\n  data: [ x ]\n"
        )
        .is_err());
    }
}
