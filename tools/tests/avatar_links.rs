//! `f2m replay --link vmc:` / `vrchat:` against receivers on loopback.
//!
//! - Pure Rust (`rosc`'s decoder, always runs): every datagram decodes, every address and
//!   argument type is what the VMC spec and VRChat's OSC tracker page give, the global
//!   joint positions rebuilt from the VMC root and the bones' local positions and
//!   rotations (along Unity's Humanoid hierarchy, written out here) match the replay's
//!   joints as sent (`link_joints_in_head_m`, mirrored `x -> -x` into Unity's frame,
//!   raised by the root height) within 1 mm, and VRChat's tracker positions match the
//!   same joints within 1 mm, their Euler angles (Unity order) the joints' global
//!   rotations within 0.1 degree.
//! - Independent receiver: `tests/peers/osc/check_osc.py` (python-osc, a real
//!   `BlockingOSCUDPServer`) checks the same; skipped with a loud message when python-osc
//!   is not installed (set `F2M_PYTHON` to an interpreter that has it).
//! - A non-loopback destination is refused unless `--allow-remote-osc`.

use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use f2m_runtime::link::osc::rosc::{self, OscPacket, OscType};
use glam::{Quat, Vec3};
use serde_json::Value;

mod common;
use common::{root};

const REC: &str = "models/demo/demo.f2mrec";
const ROOT_HEIGHT_M: f32 = 1.6;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("f2m_avatar_{}_{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `f2m replay` with `link` to a loopback socket and returns (its output, every
/// datagram received, the JSON lines).
fn replay_to(link: &str, extra: &[&str]) -> (Output, Vec<Vec<u8>>, Vec<Value>) {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let port = sock.local_addr().unwrap().port();
    let done = Arc::new(AtomicBool::new(false));
    let d2 = done.clone();
    let rx = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = [0u8; 65536];
        let mut idle_after_done = 0;
        // Bounded: stops 0.5 s after the sender exits, or after 10 minutes.
        for _ in 0..12_000 {
            match sock.recv(&mut buf) {
                Ok(n) => got.push(buf[..n].to_vec()),
                Err(_) if d2.load(Ordering::SeqCst) => {
                    idle_after_done += 1;
                    if idle_after_done > 10 {
                        break;
                    }
                }
                Err(_) => {}
            }
        }
        got
    });
    let dir = tmp(&link.replace(':', "_"));
    let jsonl = dir.join("replay.jsonl");
    let spec = format!("{link}:127.0.0.1:{port}");
    let mut args = vec!["replay", REC, "--link", &spec, "--out", jsonl.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    let out = Command::new(env!("CARGO_BIN_EXE_f2m")).current_dir(root()).args(&args).output().unwrap();
    done.store(true, Ordering::SeqCst);
    let datagrams = rx.join().unwrap();
    let lines = std::fs::read_to_string(&jsonl)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (out, datagrams, lines)
}

fn floats(args: &[OscType]) -> Vec<f32> {
    args.iter()
        .map(|a| match a {
            OscType::Float(f) => *f,
            other => panic!("expected a float argument, found {other:?}"),
        })
        .collect()
}

fn row3(v: &Value, j: usize) -> Vec3 {
    let r = &v[j];
    Vec3::new(r[0].as_f64().unwrap() as f32, r[1].as_f64().unwrap() as f32, r[2].as_f64().unwrap() as f32)
}

fn mirror(v: Vec3) -> Vec3 {
    Vec3::new(-v.x, v.y, v.z)
}

/// Unity's Humanoid hierarchy (parent of each bone) and the SMPL joint each bone is,
/// written out independently of the code under test.
const HUMANOID: [(&str, Option<&str>, usize); 22] = [
    ("Hips", None, 0),
    ("Spine", Some("Hips"), 3),
    ("Chest", Some("Spine"), 6),
    ("UpperChest", Some("Chest"), 9),
    ("Neck", Some("UpperChest"), 12),
    ("Head", Some("Neck"), 15),
    ("LeftShoulder", Some("UpperChest"), 13),
    ("LeftUpperArm", Some("LeftShoulder"), 16),
    ("LeftLowerArm", Some("LeftUpperArm"), 18),
    ("LeftHand", Some("LeftLowerArm"), 20),
    ("RightShoulder", Some("UpperChest"), 14),
    ("RightUpperArm", Some("RightShoulder"), 17),
    ("RightLowerArm", Some("RightUpperArm"), 19),
    ("RightHand", Some("RightLowerArm"), 21),
    ("LeftUpperLeg", Some("Hips"), 1),
    ("LeftLowerLeg", Some("LeftUpperLeg"), 4),
    ("LeftFoot", Some("LeftLowerLeg"), 7),
    ("LeftToes", Some("LeftFoot"), 10),
    ("RightUpperLeg", Some("Hips"), 2),
    ("RightLowerLeg", Some("RightUpperLeg"), 5),
    ("RightFoot", Some("RightLowerLeg"), 8),
    ("RightToes", Some("RightFoot"), 11),
];

#[test]
fn vmc_bundles_rebuild_the_replayed_joints() {
    let (out, datagrams, lines) = replay_to("vmc", &[]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("vmc link to 127.0.0.1:") && stdout.contains("filter on"), "{stdout}");
    assert_eq!(lines.len(), 24);
    assert_eq!(datagrams.len(), lines.len(), "one bundle per pose");
    let mut last_t = -1.0f32;
    let mut worst_m = 0.0f32;
    for (d, line) in datagrams.iter().zip(&lines) {
        let (rest, packet) = rosc::decoder::decode_udp(d).expect("a valid OSC packet");
        assert!(rest.is_empty());
        let OscPacket::Bundle(b) = packet else { panic!("expected a bundle") };
        let mut bones = std::collections::HashMap::new();
        let mut root = None;
        let mut saw_ok = false;
        for p in &b.content {
            let OscPacket::Message(m) = p else { panic!("nested bundle") };
            match m.addr.as_str() {
                "/VMC/Ext/OK" => {
                    assert_eq!(m.args, vec![OscType::Int(1), OscType::Int(3), OscType::Int(0), OscType::Int(1)]);
                    saw_ok = true;
                }
                "/VMC/Ext/T" => {
                    let t = floats(&m.args);
                    assert_eq!(t.len(), 1);
                    assert!(t[0] > last_t, "time goes forward");
                    last_t = t[0];
                }
                "/VMC/Ext/Root/Pos" | "/VMC/Ext/Bone/Pos" => {
                    assert_eq!(m.args.len(), 8, "{}: string + 7 floats", m.addr);
                    let OscType::String(name) = &m.args[0] else { panic!("{}: first argument a string", m.addr) };
                    let f = floats(&m.args[1..]);
                    let q = Quat::from_xyzw(f[3], f[4], f[5], f[6]);
                    assert!((q.length() - 1.0).abs() < 1e-5, "{name}: unit quaternion");
                    let tr = (Vec3::new(f[0], f[1], f[2]), q);
                    if m.addr.ends_with("Root/Pos") {
                        assert_eq!(name, "root");
                        root = Some(tr);
                    } else {
                        assert!(HUMANOID.iter().any(|h| h.0 == name), "unknown bone {name}");
                        assert!(bones.insert(name.clone(), tr).is_none(), "{name} twice");
                    }
                }
                other => panic!("unexpected address {other}"),
            }
        }
        assert!(saw_ok && root.is_some() && bones.len() == 22);
        let (rp, rq) = root.unwrap();
        // Forward kinematics along the Humanoid tree.
        let mut global: std::collections::HashMap<&str, (Vec3, Quat)> = Default::default();
        for (name, parent, smpl) in HUMANOID {
            let (lp, lq) = bones[name];
            let (pp, pq) = match parent {
                Some(p) => global[p],
                None => (rp, rq),
            };
            let g = (pp + pq * lp, pq * lq);
            global.insert(name, g);
            let want = mirror(row3(&line["link_joints_in_head_m"], smpl)) + Vec3::new(0.0, ROOT_HEIGHT_M, 0.0);
            worst_m = worst_m.max((g.0 - want).length());
        }
    }
    println!("vmc: {} bundles, worst rebuilt joint error {:.3e} m", datagrams.len(), worst_m);
    assert!(worst_m < 1e-3, "rebuilt joints within 1 mm: {worst_m} m");
}

/// Unity's `Quaternion.Euler(x, y, z)`: z first, then x, then y.
fn unity_euler(e: &[f32]) -> Quat {
    let r = |d: f32| d.to_radians();
    Quat::from_rotation_y(r(e[1])) * Quat::from_rotation_x(r(e[0])) * Quat::from_rotation_z(r(e[2]))
}

#[test]
fn vrchat_trackers_are_the_replayed_joints() {
    let (out, datagrams, lines) = replay_to("vrchat", &["--filter", "off", "--vrchat-trackers", "hip=1,chest=2,left_foot=3,right_foot=4,left_knee=5,right_knee=6,left_elbow=7,right_elbow=8"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("filter off"), "{stdout}");
    assert_eq!(datagrams.len(), lines.len() * 18, "head + 8 trackers, position and rotation each");
    let parts = [0usize, 9, 7, 8, 4, 5, 18, 19];
    let (mut worst_m, mut worst_deg) = (0.0f32, 0.0f32);
    for (frame, line) in datagrams.chunks(18).zip(&lines) {
        // Filter off: what was sent is the raw pose.
        assert_eq!(line["link_joints_in_head_m"], line["joints_in_head_m"]);
        let rot = &line["link_rotations_xyzw"];
        let mut global = [Quat::IDENTITY; 24];
        let parents = f2m_runtime::link::avatar::SMPL_PARENTS;
        for j in 0..24 {
            let r = &rot[j];
            let q = Quat::from_xyzw(
                r[0].as_f64().unwrap() as f32,
                r[1].as_f64().unwrap() as f32,
                r[2].as_f64().unwrap() as f32,
                r[3].as_f64().unwrap() as f32,
            );
            global[j] = if j == 0 { q } else { global[parents[j] as usize] * q };
        }
        for (k, d) in frame.iter().enumerate() {
            let (_, p) = rosc::decoder::decode_udp(d).unwrap();
            let OscPacket::Message(m) = p else { panic!("VRChat gets plain messages") };
            let f = floats(&m.args);
            assert_eq!(f.len(), 3, "{}", m.addr);
            let (who, what) = match k {
                0 => ("head".to_string(), "position"),
                1 => ("head".to_string(), "rotation"),
                _ => (((k - 2) / 2 + 1).to_string(), if k % 2 == 0 { "position" } else { "rotation" }),
            };
            assert_eq!(m.addr, format!("/tracking/trackers/{who}/{what}"));
            if who == "head" {
                assert_eq!(f, vec![0.0; 3], "the head frame's origin, unrotated");
                continue;
            }
            let j = parts[(k - 2) / 2];
            if what == "position" {
                worst_m = worst_m.max((Vec3::from_slice(&f) - mirror(row3(&line["link_joints_in_head_m"], j))).length());
            } else {
                let g = global[j];
                let want = Quat::from_xyzw(g.x, -g.y, -g.z, g.w);
                worst_deg = worst_deg.max(unity_euler(&f).angle_between(want).to_degrees());
            }
        }
    }
    println!("vrchat: {} frames, worst position {:.3e} m, worst rotation {:.3e} deg", lines.len(), worst_m, worst_deg);
    assert!(worst_m < 1e-3, "{worst_m} m");
    assert!(worst_deg < 0.1, "{worst_deg} deg");
}

#[test]
fn non_loopback_destinations_are_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_f2m"))
        .current_dir(root())
        .args(["replay", REC, "--link", "vmc:192.0.2.10:39539", "--frames", "1", "-q"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("not a loopback address") && stderr.contains("--allow-remote-osc"), "{stderr}");
}

fn python_with(module: &str) -> Option<String> {
    let candidates = std::env::var("F2M_PYTHON").into_iter().chain(["python3".to_string()]);
    candidates.into_iter().find(|py| {
        Command::new(py).args(["-c", &format!("import {module}")]).output().is_ok_and(|o| o.status.success())
    })
}

#[test]
fn python_osc_receiver_decodes_and_rebuilds() {
    let Some(py) = python_with("pythonosc") else {
        eprintln!(
            "\n*** SKIPPED python_osc_receiver_decodes_and_rebuilds: python-osc is not installed \
             (pip install -r tests/peers/osc/requirements.txt, or set F2M_PYTHON). The pure-Rust \
             rosc tests in this file checked the same properties. ***\n"
        );
        return;
    };
    let f2m = env!("CARGO_BIN_EXE_f2m");
    let out = Command::new(&py)
        .current_dir(root())
        .args(["tests/peers/osc/check_osc.py", "--f2m", f2m, "--rec", REC])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("vmc: OK") && stdout.contains("vrchat: OK"), "{stdout}");
}
