//! fish2meshd end to end on this host: a recording source, the UDP link on loopback, a
//! receiver in the test. Uses the fixed-random-weights fixture graph (the shipped model
//! is exercised by the replay tests); what is checked here is the daemon: packets,
//! counters, scheduling under a slow model, and shutdown.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use f2m_runtime::link::secure::keyfile;
use f2m_runtime::link::{Message, Opener, TrackingState, UdpReceiver};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn daemon(port: u16, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_fish2meshd"));
    if !extra.contains(&"--key") {
        c.arg("--plaintext");
    }
    c.current_dir(root())
        .arg("--source")
        .arg(format!("recording:{}", root().join("tests/fixtures/replay_small.f2mrec").display()))
        .arg("--link")
        .arg(format!("udp:127.0.0.1:{port}"))
        .arg("--model")
        .arg(root().join("tests/fixtures/random_edge.onnx"))
        // The built-in tables are for the shipped model and lens, not this fixture.
        .args(["--tables", "build"])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

struct Received {
    poses: Vec<f2m_runtime::link::LinkPose>,
    status: u32,
    heartbeats: u32,
    gaps: u64,
    corrupt: u64,
}

fn drain(rx: &mut UdpReceiver, until: impl Fn(&Received) -> bool, limit: Duration) -> Received {
    let mut r = Received { poses: vec![], status: 0, heartbeats: 0, gaps: 0, corrupt: 0 };
    let t0 = Instant::now();
    while t0.elapsed() < limit && !until(&r) {
        if let Ok(Some(a)) = rx.recv(Some(Duration::from_millis(50))) {
            match a.repr.message {
                Message::Pose(p) => r.poses.push(p),
                Message::Status(_) => r.status += 1,
                Message::Heartbeat(_) => r.heartbeats += 1,
            }
        }
    }
    let st = rx.stats();
    r.gaps = st.gaps;
    r.corrupt = st.corrupt;
    r
}

fn summary_count(stderr: &str, key: &str) -> Option<u64> {
    // "... 12 poses emitted; ..."
    let line = stderr.lines().rev().find(|l| l.contains("poses emitted"))?;
    if key == "poses" {
        return line.split("fish2meshd: ").nth(1)?.split_whitespace().next()?.parse().ok();
    }
    let i = line.find(key)?;
    line[i + key.len()..].split_whitespace().next()?.trim_end_matches(';').parse().ok()
}

#[test]
fn shipped_model_runs_on_the_tables_in_flash() {
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().port();
    let out = Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .args(["--source", "recording:models/demo/demo.f2mrec", "--frames", "3", "--no-pace", "--plaintext"])
        .arg("--link")
        .arg(format!("udp:127.0.0.1:{port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "fish2meshd failed: {stderr}");
    assert!(stderr.contains("tables: built in (from models/edge/tables)"), "{stderr}");
    let r = drain(&mut rx, |r| r.poses.len() >= 3, Duration::from_secs(5));
    assert_eq!(r.poses.len(), 3, "{stderr}");
}

#[test]
fn tables_in_flash_for_another_model_refuse_to_start() {
    let out = Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .args(["--source", "recording:models/demo/demo.f2mrec", "--frames", "1", "--link", "udp:127.0.0.1:9", "--plaintext"])
        .arg("--model")
        .arg(root().join("tests/fixtures/random_edge.onnx"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "must refuse: {stderr}");
    assert!(stderr.contains("models/edge/tables/") && stderr.contains(".f2mt (built in)"), "names the table: {stderr}");
    assert!(stderr.contains("model"), "says the model differs: {stderr}");
}

#[test]
fn emits_every_frame_then_stops() {
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().port();
    let out = daemon(port, &["--frames", "4", "--no-pace"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "fish2meshd failed: {stderr}");
    let r = drain(&mut rx, |r| r.poses.len() >= 4 && r.status >= 2, Duration::from_secs(5));
    assert_eq!(r.poses.len(), 4, "{stderr}");
    assert!(r.status >= 2, "a status at start and one at shutdown: {}", r.status);
    assert_eq!(r.corrupt, 0);
    assert_eq!(r.gaps, 0);
    for p in &r.poses {
        assert!(p.joints_in_head_m.iter().flatten().all(|v| v.is_finite()));
        assert!(p.rotations.is_some() && p.betas.is_some());
        // The shipped graph has no `joints_aux` output: the confidence is unknown, never
        // the in-view fraction; the in-view mask comes with every pose.
        assert!((0.0..=1.0).contains(&p.confidence) || p.confidence == f2m_runtime::link::CONFIDENCE_UNKNOWN);
        assert!(p.in_view_mask.is_some_and(|m| m < 1 << 24));
    }
    assert_eq!(summary_count(&stderr, "poses"), Some(4), "{stderr}");
}

#[test]
fn sigterm_mid_stream_loses_nothing_handed_to_the_link() {
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().port();
    let mut child = daemon(port, &["--loop"]).spawn().unwrap();
    // Let some poses flow, then stop the daemon.
    let r1 = drain(&mut rx, |r| r.poses.len() >= 6, Duration::from_secs(60));
    assert!(r1.poses.len() >= 6, "no poses before SIGTERM");
    // SAFETY: sending a signal to our own child process.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    use std::io::Read;
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    assert!(status.success(), "exit after SIGTERM: {status:?}\n{stderr}");
    let r2 = drain(&mut rx, |_| false, Duration::from_millis(500));
    let received = (r1.poses.len() + r2.poses.len()) as u64;
    let emitted = summary_count(&stderr, "poses").expect("summary line");
    assert_eq!(received, emitted, "every pose handed to the link arrived\n{stderr}");
    assert!(r2.status >= 1 || r1.status >= 2, "final status packet");
    assert_eq!(r1.gaps + r2.gaps, 0);
}

#[test]
fn slow_inference_drops_stale_frames_and_keeps_latency_bounded() {
    // The recording plays at 30 fps; inference is made 100 ms slower than that.
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().port();
    let out = daemon(port, &["--loop", "--frames", "12", "--slow-ms", "100"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stale = summary_count(&stderr, "stale dropped").expect("stale count");
    assert!(stale >= 12, "frames arriving during slow inference are dropped as stale: {stale}\n{stderr}");
    let p99 = summary_count(&stderr, "p99").expect("p99");
    // Capture -> emit stays within one inference (plus the artificial 100 ms) and a
    // frame period, instead of growing with the backlog.
    assert!(p99 < 1_000_000, "p99 capture->emit {p99} us\n{stderr}");
    let r = drain(&mut rx, |r| r.poses.len() >= 12, Duration::from_secs(5));
    assert_eq!(r.poses.len(), 12);
    eprintln!("{}", stderr.lines().last().unwrap_or(""));
}

#[test]
fn workers_share_the_frames_and_send_every_pose_in_capture_order() {
    // Two inference threads on alternating frames of a recording replayed as fast as it
    // can go (lossless): every frame's pose arrives, in the order the frames were taken
    // (capture time strictly increasing), each identical in kind to a one-worker pose.
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().port();
    let out = daemon(port, &["--loop", "--frames", "16", "--no-pace", "--workers", "2"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "fish2meshd --workers 2 failed: {stderr}");
    let r = drain(&mut rx, |r| r.poses.len() >= 16 && r.status >= 2, Duration::from_secs(10));
    assert_eq!(r.poses.len(), 16, "{stderr}");
    assert_eq!(summary_count(&stderr, "poses"), Some(16), "{stderr}");
    assert_eq!(summary_count(&stderr, "stale dropped"), Some(0), "a lossless replay drops nothing: {stderr}");
    assert_eq!(summary_count(&stderr, "pipeline errors"), Some(0), "{stderr}");
    for w in r.poses.windows(2) {
        assert!(w[1].ts_capture_ns > w[0].ts_capture_ns, "poses out of capture order: {} then {}", w[0].ts_capture_ns, w[1].ts_capture_ns);
    }
    assert!(r.poses.iter().all(|p| p.joints_in_head_m.iter().flatten().all(|v| v.is_finite())));
    // And a worker count out of range is refused by value.
    let bad = daemon(port, &["--workers", "0"]).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("workers"), "{}", String::from_utf8_lossy(&bad.stderr));
}

/// A fresh owner-only key file in a directory of its own.
fn key_file(name: &str) -> (PathBuf, f2m_runtime::link::LinkKey) {
    let dir = std::env::temp_dir().join(format!("f2m-daemon-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("link.key");
    let key = keyfile::generate(7).unwrap();
    keyfile::write(&path, &key).unwrap();
    (path, key)
}

#[test]
fn sealed_link_end_to_end_and_a_plaintext_receiver_gets_nothing() {
    let (path, key) = key_file("sealed");
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap().with_opener(Opener::new(&key));
    let port = rx.local_addr().port();
    let out = daemon(port, &["--frames", "4", "--no-pace", "--key", path.to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "fish2meshd failed: {stderr}");
    assert!(stderr.contains("link sealed with key id 7"), "{stderr}");
    let r = drain(&mut rx, |r| r.poses.len() >= 4 && r.status >= 2, Duration::from_secs(5));
    assert_eq!(r.poses.len(), 4, "{stderr}");
    let c = *rx.secure_counts().unwrap();
    assert_eq!(c.dropped(), 0, "{c:?}");
    assert_eq!(c.boots, 1);

    // The same daemon to a receiver that does not hold the key: everything refused.
    let mut plain = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let port = plain.local_addr().port();
    let out = daemon(port, &["--frames", "2", "--no-pace", "--key", path.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success());
    let r = drain(&mut plain, |_| false, Duration::from_millis(500));
    assert_eq!(r.poses.len() + r.status as usize + r.heartbeats as usize, 0, "a sealed packet read as plaintext");
    assert!(plain.stats().corrupt >= 4, "sealed packets are not FM packets: {:?}", plain.stats().corrupt);
}

#[test]
fn refuses_an_unsealed_link_unless_told_and_a_readable_key() {
    let out = Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .args(["--source", "recording:models/demo/demo.f2mrec", "--frames", "1", "--link", "udp:127.0.0.1:9"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("plaintext") && stderr.contains("--key"), "{stderr}");

    let (path, _) = key_file("perm");
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .args(["--source", "recording:models/demo/demo.f2mrec", "--frames", "1", "--link", "udp:127.0.0.1:9", "--key"])
        .arg(&path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains(path.to_str().unwrap()) && stderr.contains("0644") && stderr.contains("0600"), "{stderr}");
}

#[test]
fn reports_on_the_link_while_the_camera_is_missing_and_exits_0_on_sigterm() {
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .args(["--source", "v4l:/dev/video-f2m-missing", "--plaintext", "--link"])
        .arg(format!("udp:127.0.0.1:{port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (mut heartbeats, mut no_camera) = (0, None);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(5) && (heartbeats < 2 || no_camera.is_none()) {
        if let Ok(Some(a)) = rx.recv(Some(Duration::from_millis(50))) {
            match a.repr.message {
                Message::Heartbeat(_) => heartbeats += 1,
                Message::Status(s) if s.state == TrackingState::NoCamera => no_camera = Some(s.code),
                _ => {}
            }
        }
    }
    // SAFETY: sending a signal to our own child process.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    assert!(heartbeats >= 2, "heartbeats while waiting: {heartbeats}");
    assert_eq!(no_camera, Some(2), "NoCamera with ENOENT");
    assert!(status.success(), "SIGTERM while waiting exits 0: {status:?}");
}

#[test]
fn a_model_that_fails_to_load_is_reported_with_status_1000() {
    let mut rx = UdpReceiver::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().port();
    let out = Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .args(["--source", "recording:tests/fixtures/replay_small.f2mrec", "--frames", "1", "--plaintext"])
        .args(["--model", "tests/fixtures/no-such-model.onnx", "--tables", "build", "--link"])
        .arg(format!("udp:127.0.0.1:{port}"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let mut code = None;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) && code.is_none() {
        if let Ok(Some(a)) = rx.recv(Some(Duration::from_millis(50))) {
            if let Message::Status(s) = a.repr.message {
                if s.state == TrackingState::Error {
                    code = Some(s.code);
                }
            }
        }
    }
    assert_eq!(code, Some(1000), "{}", String::from_utf8_lossy(&out.stderr));
}
