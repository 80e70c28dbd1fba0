//! One line of a `gt.jsonl` file (the ground truth beside image frames that
//! `f2m recording import` reads, and that `f2m recording export` writes): sequence,
//! capture time and, when `joints_in_cam_m` is present, a [`GroundTruth`] block. Every
//! error names the place (`file line N`), the field and what was expected.

use serde_json::{Map, Value};

use super::wire::{gt_flags, GroundTruth};
use crate::smpl::NUM_JOINTS as JOINTS;

/// Why a line is refused: the place, the field and what was expected, in words.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct GtLineError(pub String);

fn err(msg: String) -> GtLineError {
    GtLineError(msg)
}

/// One parsed line.
#[derive(Debug, Clone, PartialEq)]
pub struct GtLine {
    /// `seq`, when present.
    pub seq: Option<u64>,
    /// `ts_capture_ns`, when present.
    pub ts_capture_ns: Option<u64>,
    /// The ground truth, when the line carries `joints_in_cam_m`.
    pub gt: Option<GroundTruth>,
}

fn field<'v>(line: &'v Map<String, Value>, key: &str, at: &str) -> Result<&'v Value, GtLineError> {
    line.get(key).ok_or_else(|| err(format!("{at}: missing field `{key}`")))
}

fn f32_of(v: &Value, at: &str, key: &str) -> Result<f32, GtLineError> {
    match v {
        Value::Null => Ok(f32::NAN),
        Value::Number(n) => n.as_f64().map(|x| x as f32).ok_or_else(|| err(format!("{at}: field `{key}`: expected a number"))),
        _ => Err(err(format!("{at}: field `{key}`: expected a number or null, found {v}"))),
    }
}

fn vec_of<const N: usize>(v: &Value, at: &str, key: &str) -> Result<[f32; N], GtLineError> {
    let a = v
        .as_array()
        .filter(|a| a.len() == N)
        .ok_or_else(|| err(format!("{at}: field `{key}`: expected {N} numbers")))?;
    let mut out = [0f32; N];
    for (o, x) in out.iter_mut().zip(a) {
        *o = f32_of(x, at, key)?;
    }
    Ok(out)
}

fn mat_of<const M: usize, const N: usize>(v: &Value, at: &str, key: &str) -> Result<[[f32; N]; M], GtLineError> {
    let a = v
        .as_array()
        .filter(|a| a.len() == M)
        .ok_or_else(|| err(format!("{at}: field `{key}`: expected {M} rows of {N} numbers")))?;
    let mut out = [[0f32; N]; M];
    for (o, r) in out.iter_mut().zip(a) {
        *o = vec_of::<N>(r, at, key)?;
    }
    Ok(out)
}

fn uint_of(line: &Map<String, Value>, key: &str, at: &str) -> Result<Option<u64>, GtLineError> {
    match line.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => v
            .as_u64()
            .map(Some)
            .ok_or_else(|| err(format!("{at}: field `{key}`: expected a non-negative integer, found {v}"))),
    }
}

/// Parses one line; `at` names it in errors, `width_px` x `height_px` is the frame size
/// (joints whose 2D position falls outside it are not `in_image` unless the line says).
pub fn parse_gt_line(text: &str, at: &str, width_px: u32, height_px: u32) -> Result<GtLine, GtLineError> {
    let v: Value = serde_json::from_str(text).map_err(|e| err(format!("{at}: not JSON ({e})")))?;
    let line = v.as_object().ok_or_else(|| err(format!("{at}: expected a JSON object")))?;
    let seq = uint_of(line, "seq", at)?;
    let ts_capture_ns = uint_of(line, "ts_capture_ns", at)?;
    if !line.contains_key("joints_in_cam_m") {
        return Ok(GtLine { seq, ts_capture_ns, gt: None });
    }
    let mut g = GroundTruth {
        subject_id: uint_of(line, "subject_id", at)?.unwrap_or(0) as u32,
        betas: vec_of::<10>(field(line, "betas", at)?, at, "betas")?,
        pose_axis_angle: mat_of::<JOINTS, 3>(field(line, "pose_axis_angle", at)?, at, "pose_axis_angle")?,
        transl_m: vec_of::<3>(field(line, "transl_m", at)?, at, "transl_m")?,
        joints_in_cam_m: mat_of::<JOINTS, 3>(field(line, "joints_in_cam_m", at)?, at, "joints_in_cam_m")?,
        joints_2d_px: mat_of::<JOINTS, 2>(field(line, "joints_2d_px", at)?, at, "joints_2d_px")?,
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
    g.in_image = uint_of(line, "in_image", at)?.map_or(inside, |x| x as u32);
    g.visible = uint_of(line, "visible", at)?.map_or(g.in_image, |x| x as u32);
    if line.get("occlusion_tested").and_then(Value::as_bool).unwrap_or(false) {
        g.flags |= gt_flags::OCCLUSION_TESTED;
    }
    Ok(GtLine { seq, ts_capture_ns, gt: Some(g) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_without_joints_has_no_ground_truth() {
        let l = parse_gt_line(r#"{"seq": 3, "ts_capture_ns": 10}"#, "gt.jsonl line 1", 8, 8).unwrap();
        assert_eq!((l.seq, l.ts_capture_ns, l.gt), (Some(3), Some(10), None));
    }

    #[test]
    fn errors_name_the_line_and_field() {
        let e = parse_gt_line(r#"{"seq": -1}"#, "gt.jsonl line 4", 8, 8).unwrap_err().0;
        assert!(e.contains("gt.jsonl line 4") && e.contains("`seq`") && e.contains("non-negative"), "{e}");
        let e = parse_gt_line(r#"{"joints_in_cam_m": [], "betas": [0,0,0,0,0,0,0,0,0,0]}"#, "g line 2", 8, 8).unwrap_err().0;
        assert!(e.contains("g line 2") && e.contains("pose_axis_angle"), "{e}");
        let e = parse_gt_line("[1]", "g line 9", 8, 8).unwrap_err().0;
        assert!(e.contains("JSON object"), "{e}");
    }
}
