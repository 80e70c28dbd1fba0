//! `f2m smpl`: pose a body model from JSON parameters, or write the joint decoder's
//! flash blob.
//!
//! ```text
//! f2m smpl --body models/body/open_body.npz --params pose.json [--obj posed.obj]
//! f2m smpl pose --body <npz> --params <json> [--obj <out.obj>]     (the same)
//! f2m smpl blob --body <npz> --out <file>
//! ```
//!
//! `pose.json`: `{"betas": [10 numbers], "pose_axis_angle": [[x, y, z] x 24],
//! "transl": [x, y, z]}` (radians, metres; entry 0 of the pose is the global
//! orientation; `betas` and `transl` may be omitted for zeros). Prints
//! `{"joints_m": [[x, y, z] x 24], "vertices": V}`: the posed joints plus `transl`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use f2m_runtime::smpl::rotation::axis_angle_pose_to_mat3;
use f2m_runtime::smpl::{write_obj, BodyModel, JointDecoder, NUM_BETAS, NUM_JOINTS};
use glam::{Mat3, Vec3};
use serde_json::Value;

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    action: Option<Action>,
    #[command(flatten)]
    pose: PoseArgs,
}

#[derive(clap::Subcommand)]
enum Action {
    /// Pose the body: print the joints as JSON, optionally write the mesh (the default).
    Pose(PoseArgs),
    /// Write the compact joint decoder's flash blob (versioned, CRC-32 checked).
    Blob(BlobArgs),
}

#[derive(clap::Args)]
struct PoseArgs {
    /// SMPL-layout body model (.npz).
    #[arg(long, required = true)]
    body: Option<PathBuf>,
    /// Parameters as JSON: {"betas": [10], "pose_axis_angle": [[x,y,z] x 24], "transl": [3]}.
    #[arg(long, required = true)]
    params: Option<PathBuf>,
    /// Also write the posed mesh as Wavefront OBJ.
    #[arg(long)]
    obj: Option<PathBuf>,
}

#[derive(clap::Args)]
struct BlobArgs {
    /// SMPL-layout body model (.npz).
    #[arg(long)]
    body: PathBuf,
    /// Output blob file.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    match a.action {
        Some(Action::Pose(p)) => pose(p),
        Some(Action::Blob(b)) => blob(b),
        None => pose(a.pose),
    }
}

fn load_body(path: &Path) -> anyhow::Result<BodyModel> {
    Ok(BodyModel::load(path)?)
}

/// The parameters of one pose.
#[derive(Debug, PartialEq)]
struct Params {
    betas: [f32; NUM_BETAS],
    pose_axis_angle: [Vec3; NUM_JOINTS],
    transl: Vec3,
}

fn numbers<const N: usize>(file: &Path, field: &str, v: &Value) -> anyhow::Result<[f32; N]> {
    let Some(items) = v.as_array() else {
        bail!("{}: field `{field}`: expected an array of {N} numbers, found {}", file.display(), kind(v));
    };
    if items.len() != N {
        bail!("{}: field `{field}`: expected {N} numbers, found {}", file.display(), items.len());
    }
    let mut out = [0.0f32; N];
    for (i, (o, item)) in out.iter_mut().zip(items).enumerate() {
        let Some(x) = item.as_f64() else {
            bail!("{}: field `{field}[{i}]`: expected a number, found {}", file.display(), kind(item));
        };
        *o = x as f32;
        if !o.is_finite() {
            bail!("{}: field `{field}[{i}]`: {x} does not fit a finite f32", file.display());
        }
    }
    Ok(out)
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn parse_params(file: &Path, text: &str) -> anyhow::Result<Params> {
    let v: Value = serde_json::from_str(text).with_context(|| format!("{}: not valid JSON", file.display()))?;
    let Some(obj) = v.as_object() else {
        bail!("{}: expected a JSON object with `betas`, `pose_axis_angle`, `transl`, found {}", file.display(), kind(&v));
    };
    for key in obj.keys() {
        if !["betas", "pose_axis_angle", "transl"].contains(&key.as_str()) {
            bail!("{}: unknown field `{key}` (expected `betas`, `pose_axis_angle`, `transl`)", file.display());
        }
    }
    let betas = match obj.get("betas") {
        Some(b) => numbers::<NUM_BETAS>(file, "betas", b)?,
        None => [0.0; NUM_BETAS],
    };
    let transl = match obj.get("transl") {
        Some(t) => Vec3::from_array(numbers::<3>(file, "transl", t)?),
        None => Vec3::ZERO,
    };
    let Some(pose) = obj.get("pose_axis_angle") else {
        bail!("{}: missing field `pose_axis_angle` (expected {NUM_JOINTS} [x, y, z] axis-angle vectors)", file.display());
    };
    let Some(rows) = pose.as_array() else {
        bail!("{}: field `pose_axis_angle`: expected an array of {NUM_JOINTS} [x, y, z], found {}", file.display(), kind(pose));
    };
    if rows.len() != NUM_JOINTS {
        bail!("{}: field `pose_axis_angle`: expected {NUM_JOINTS} [x, y, z] vectors, found {}", file.display(), rows.len());
    }
    let mut pose_axis_angle = [Vec3::ZERO; NUM_JOINTS];
    for (j, (o, row)) in pose_axis_angle.iter_mut().zip(rows).enumerate() {
        *o = Vec3::from_array(numbers::<3>(file, &format!("pose_axis_angle[{j}]"), row)?);
    }
    Ok(Params { betas, pose_axis_angle, transl })
}

fn pose(a: PoseArgs) -> anyhow::Result<()> {
    let (Some(body_path), Some(params_path)) = (a.body, a.params) else {
        bail!("f2m smpl needs --body <npz> and --params <json>");
    };
    let text = std::fs::read_to_string(&params_path).with_context(|| format!("reading {}", params_path.display()))?;
    let p = parse_params(&params_path, &text)?;
    let body = load_body(&body_path)?;
    let mut rots = [Mat3::IDENTITY; NUM_JOINTS];
    axis_angle_pose_to_mat3(&p.pose_axis_angle, &mut rots)
        .with_context(|| format!("{}: field `pose_axis_angle`", params_path.display()))?;
    let mut verts = vec![Vec3::ZERO; body.num_vertices()];
    let mut joints = [Vec3::ZERO; NUM_JOINTS];
    body.skin(&p.betas, &rots, p.transl, &mut verts, &mut joints)?;
    if let Some(obj) = &a.obj {
        write_obj(obj, &verts, body.faces())?;
    }
    let joints_m: Vec<[f32; 3]> = joints.iter().map(|j| j.to_array()).collect();
    println!("{}", serde_json::json!({ "joints_m": joints_m, "vertices": body.num_vertices() }));
    Ok(())
}

fn blob(a: BlobArgs) -> anyhow::Result<()> {
    let body = load_body(&a.body)?;
    let dec = JointDecoder::from_body(&body);
    let mut bytes = vec![0u8; JointDecoder::BLOB_LEN];
    let n = dec.to_blob(&mut bytes)?;
    // Read it back before trusting it with the flash.
    JointDecoder::from_blob(&bytes[..n]).context("the blob just written does not read back")?;
    std::fs::write(&a.out, &bytes[..n]).with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!("wrote {} ({n} bytes, joint decoder of {})", a.out.display(), a.body.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> anyhow::Result<Params> {
        parse_params(Path::new("p.json"), text)
    }

    fn pose_json(rows: usize) -> String {
        let rows: Vec<String> = (0..rows).map(|j| format!("[{}, 0, 0]", j as f32 * 0.01)).collect();
        format!("[{}]", rows.join(", "))
    }

    #[test]
    fn parses_a_full_parameter_file() {
        let text = format!(
            r#"{{"betas": [1,2,3,4,5,6,7,8,9,10], "pose_axis_angle": {}, "transl": [0.5, -1, 2]}}"#,
            pose_json(24)
        );
        let p = parse(&text).unwrap();
        assert_eq!(p.betas[9], 10.0);
        assert_eq!(p.pose_axis_angle[3], Vec3::new(0.03, 0.0, 0.0));
        assert_eq!(p.transl, Vec3::new(0.5, -1.0, 2.0));
        let p = parse(&format!(r#"{{"pose_axis_angle": {}}}"#, pose_json(24))).unwrap();
        assert_eq!((p.betas, p.transl), ([0.0; 10], Vec3::ZERO));
    }

    #[test]
    fn errors_name_the_field_and_expected_length() {
        let err = |t: &str| format!("{:#}", parse(t).unwrap_err());
        let e = err(&format!(r#"{{"betas": [1,2,3], "pose_axis_angle": {}}}"#, pose_json(24)));
        assert!(e.contains("p.json") && e.contains("`betas`") && e.contains("expected 10 numbers, found 3"), "{e}");
        let e = err(&format!(r#"{{"pose_axis_angle": {}}}"#, pose_json(23)));
        assert!(e.contains("`pose_axis_angle`") && e.contains("expected 24") && e.contains("found 23"), "{e}");
        let e = err(r#"{"pose_axis_angle": [[0,0]]}"#);
        assert!(e.contains("expected 24"), "{e}");
        let mut rows: Vec<String> = (0..24).map(|_| "[0,0,0]".to_owned()).collect();
        rows[5] = "[0,0]".to_owned();
        let e = err(&format!(r#"{{"pose_axis_angle": [{}]}}"#, rows.join(",")));
        assert!(e.contains("`pose_axis_angle[5]`") && e.contains("expected 3 numbers, found 2"), "{e}");
        rows[5] = r#"[0,"x",0]"#.to_owned();
        let e = err(&format!(r#"{{"pose_axis_angle": [{}]}}"#, rows.join(",")));
        assert!(e.contains("`pose_axis_angle[5][1]`") && e.contains("found a string"), "{e}");
        let e = err(&format!(r#"{{"transl": 3, "pose_axis_angle": {}}}"#, pose_json(24)));
        assert!(e.contains("`transl`") && e.contains("array of 3 numbers"), "{e}");
        let e = err(r#"{"betas": [0,0,0,0,0,0,0,0,0,0]}"#);
        assert!(e.contains("missing field `pose_axis_angle`"), "{e}");
        let e = err(&format!(r#"{{"beta": [], "pose_axis_angle": {}}}"#, pose_json(24)));
        assert!(e.contains("unknown field `beta`"), "{e}");
        let e = err("[1, 2");
        assert!(e.contains("not valid JSON"), "{e}");
        let e = err(&format!(r#"{{"betas": [1e39,0,0,0,0,0,0,0,0,0], "pose_axis_angle": {}}}"#, pose_json(24)));
        assert!(e.contains("`betas[0]`"), "{e}");
    }
}
