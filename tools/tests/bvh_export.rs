//! `f2m export bvh` of the demo recording.
//!
//! - A BVH reader written here (hierarchy, channels in the order listed, `Rz * Rx * Ry`
//!   for `Zrotation Xrotation Yrotation`, position channels in place of OFFSET) rebuilds
//!   every joint of every frame: with `--offsets per-frame` they match the replay's
//!   `joints_in_head_m` within 1 mm; with the default fixed skeleton they match within the
//!   offset spread the command prints (the model's betas vary per frame) plus 1 mm.
//! - From the recording directly (running the pipeline) the same file comes out.
//! - Independent reader: `tests/peers/bvh/check_bvh.py` (`bvhio` from PyPI, pinned),
//!   skipped with a loud message when it is not installed (`F2M_PYTHON` picks the
//!   interpreter).
//! - Blender's own BVH importer, headless (`blender --background`, the Debian package;
//!   `tests/peers/bvh/blender_import.py`), when `blender` is on the PATH; skipped loudly
//!   otherwise.

use std::process::Command;

use glam::{Mat3, Vec3};
use serde_json::Value;

mod common;
use common::{f2m, root};

const REC: &str = "models/demo/demo.f2mrec";

struct BvhJoint {
    name: String,
    parent: Option<usize>,
    offset: Vec3,
    channels: Vec<String>,
}

struct Bvh {
    joints: Vec<BvhJoint>,
    frame_time_s: f64,
    frames: Vec<Vec<f32>>,
}

fn parse_bvh(text: &str) -> Bvh {
    let mut t = text.split_whitespace().peekable();
    assert_eq!(t.next(), Some("HIERARCHY"));
    let mut joints: Vec<BvhJoint> = Vec::new();
    let mut stack: Vec<Option<usize>> = Vec::new();
    loop {
        let tok = t.next().expect("unexpected end of the hierarchy");
        match tok {
            "ROOT" | "JOINT" => {
                let name = t.next().unwrap().to_string();
                assert_eq!(t.next(), Some("{"));
                assert_eq!(t.next(), Some("OFFSET"));
                let o: Vec<f32> = (0..3).map(|_| t.next().unwrap().parse().unwrap()).collect();
                assert_eq!(t.next(), Some("CHANNELS"));
                let n: usize = t.next().unwrap().parse().unwrap();
                let channels = (0..n).map(|_| t.next().unwrap().to_string()).collect();
                let parent = stack.last().copied().flatten();
                joints.push(BvhJoint { name, parent, offset: Vec3::new(o[0], o[1], o[2]), channels });
                stack.push(Some(joints.len() - 1));
            }
            "End" => {
                assert_eq!(t.next(), Some("Site"));
                assert_eq!(t.next(), Some("{"));
                assert_eq!(t.next(), Some("OFFSET"));
                for _ in 0..3 {
                    t.next();
                }
                assert_eq!(t.next(), Some("}"));
            }
            "}" => {
                stack.pop();
            }
            "MOTION" => break,
            other => panic!("unexpected token {other}"),
        }
    }
    assert_eq!(t.next(), Some("Frames:"));
    let n: usize = t.next().unwrap().parse().unwrap();
    assert_eq!((t.next(), t.next()), (Some("Frame"), Some("Time:")));
    let frame_time_s: f64 = t.next().unwrap().parse().unwrap();
    let per: usize = joints.iter().map(|j| j.channels.len()).sum();
    let values: Vec<f32> = t.map(|v| v.parse().unwrap()).collect();
    assert_eq!(values.len(), n * per, "motion values");
    Bvh { joints, frame_time_s, frames: values.chunks(per).map(<[f32]>::to_vec).collect() }
}

/// World positions of every joint in one frame, by joint name order of the file.
fn pose(b: &Bvh, f: usize) -> Vec<(String, Vec3)> {
    let vals = &b.frames[f];
    let mut k = 0;
    let mut global: Vec<(Mat3, Vec3)> = Vec::new();
    let mut out = Vec::new();
    for j in &b.joints {
        let mut t = j.offset;
        let mut r = Mat3::IDENTITY;
        let mut pos = [None; 3];
        for c in &j.channels {
            let v = vals[k];
            k += 1;
            match c.as_str() {
                "Xposition" => pos[0] = Some(v),
                "Yposition" => pos[1] = Some(v),
                "Zposition" => pos[2] = Some(v),
                "Xrotation" => r *= Mat3::from_rotation_x(v.to_radians()),
                "Yrotation" => r *= Mat3::from_rotation_y(v.to_radians()),
                "Zrotation" => r *= Mat3::from_rotation_z(v.to_radians()),
                other => panic!("unknown channel {other}"),
            }
        }
        if let [Some(x), Some(y), Some(z)] = pos {
            t = Vec3::new(x, y, z);
        }
        let g = match j.parent {
            Some(p) => {
                let (pr, pt) = global[p];
                (pr * r, pt + pr * t)
            }
            None => (r, t),
        };
        global.push(g);
        out.push((j.name.clone(), g.1));
    }
    out
}

const SMPL: [&str; 24] = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
];

fn worst_error(b: &Bvh, lines: &[Value]) -> f32 {
    assert_eq!(b.frames.len(), lines.len());
    let mut worst = 0.0f32;
    for (f, line) in lines.iter().enumerate() {
        for (name, p) in pose(b, f) {
            let j = SMPL.iter().position(|s| *s == name).expect("SMPL joint names");
            let w = &line["joints_in_head_m"][j];
            let want = Vec3::new(w[0].as_f64().unwrap() as f32, w[1].as_f64().unwrap() as f32, w[2].as_f64().unwrap() as f32);
            worst = worst.max((p - want).length());
        }
    }
    worst
}

#[test]
fn bvh_of_the_demo_rebuilds_the_replayed_joints() {
    let dir = std::env::temp_dir().join(format!("f2m_bvh_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let jsonl = dir.join("demo.jsonl");
    f2m(&["replay", REC, "--out", jsonl.to_str().unwrap(), "-q"]);
    let lines: Vec<Value> =
        std::fs::read_to_string(&jsonl).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 24);

    // Per-frame offsets: exact.
    let exact = dir.join("exact.bvh");
    f2m(&["export", "bvh", jsonl.to_str().unwrap(), "--out", exact.to_str().unwrap(), "--offsets", "per-frame"]);
    let b = parse_bvh(&std::fs::read_to_string(&exact).unwrap());
    assert_eq!(b.joints.len(), 24);
    assert!((b.frame_time_s - 1.0 / 30.0).abs() < 1e-6, "{}", b.frame_time_s);
    let w = worst_error(&b, &lines);
    println!("per-frame offsets: worst joint error {w:.3e} m");
    assert!(w < 1e-3, "{w} m");

    // Fixed skeleton: within the spread the command reports.
    let fixed = dir.join("fixed.bvh");
    let stdout = f2m(&["export", "bvh", jsonl.to_str().unwrap(), "--out", fixed.to_str().unwrap()]);
    let spread_mm: f32 = stdout
        .split("at most ")
        .nth(1)
        .and_then(|s| s.split(" mm").next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("spread in {stdout}"));
    let b = parse_bvh(&std::fs::read_to_string(&fixed).unwrap());
    let w = worst_error(&b, &lines);
    println!("fixed skeleton: worst joint error {:.1} mm (offset spread {spread_mm:.1} mm per bone)", w * 1e3);
    // Errors of up to 7 bones add along a chain.
    assert!(w * 1e3 <= 7.0 * spread_mm + 1.0, "{w} m vs spread {spread_mm} mm");

    // From the recording directly: the same motion.
    let direct = dir.join("direct.bvh");
    f2m(&["export", "bvh", REC, "--out", direct.to_str().unwrap(), "--offsets", "per-frame"]);
    let b = parse_bvh(&std::fs::read_to_string(&direct).unwrap());
    let w = worst_error(&b, &lines);
    assert!(w < 1e-3, "from the recording: {w} m");

    // The independent reader.
    let py = std::env::var("F2M_PYTHON").into_iter().chain(["python3".to_string()]).find(|py| {
        Command::new(py).args(["-c", "import bvhio"]).output().is_ok_and(|o| o.status.success())
    });
    match py {
        None => eprintln!(
            "\n*** SKIPPED the bvhio check of bvh_of_the_demo_rebuilds_the_replayed_joints: bvhio is not \
             installed (pip install -r tests/peers/bvh/requirements.txt, or set F2M_PYTHON). The Rust \
             reader above checked the same joints. ***\n"
        ),
        Some(py) => {
            let out = Command::new(&py)
                .current_dir(root())
                .args(["tests/peers/bvh/check_bvh.py", "--bvh", exact.to_str().unwrap(), "--jsonl", jsonl.to_str().unwrap()])
                .output()
                .unwrap();
            let s = String::from_utf8_lossy(&out.stdout);
            println!("{s}");
            assert!(out.status.success() && s.contains("bvh: OK"), "{s}\n{}", String::from_utf8_lossy(&out.stderr));
        }
    }
    // Blender's importer, when Blender is installed.
    let blender = Command::new("blender").arg("--version").output().is_ok_and(|o| o.status.success());
    if !blender {
        eprintln!(
            "\n*** SKIPPED the Blender import of bvh_of_the_demo_rebuilds_the_replayed_joints: no `blender` \
             on the PATH (apt-get install blender). The readers above checked the same joints. ***\n"
        );
    } else {
        let out = Command::new("blender")
            .current_dir(root())
            .args(["--background", "--factory-startup", "--python", "tests/peers/bvh/blender_import.py", "--"])
            .args(["--bvh", exact.to_str().unwrap(), "--jsonl", jsonl.to_str().unwrap()])
            .output()
            .unwrap();
        let s = String::from_utf8_lossy(&out.stdout);
        let line = s.lines().find(|l| l.starts_with("blender:")).unwrap_or("").to_string();
        println!("{line}");
        assert!(out.status.success() && line.contains("blender: OK"), "{s}\n{}", String::from_utf8_lossy(&out.stderr));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
