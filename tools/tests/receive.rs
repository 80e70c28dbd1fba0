//! `f2m receive` end to end: the built binary listens on 127.0.0.1 while this test sends
//! packets with the runtime's `UdpLink`; and it decodes a file of COBS frames.

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use f2m_runtime::clock::monotonic_now_ns;
use f2m_runtime::link::fault::TrickleSink;
use f2m_runtime::link::{
    FramedWriter, Heartbeat, Message, LinkPose, Repr, Status, TrackingState, UdpLink, MAX_PACKET_LEN,
};
use serde_json::Value;

fn f2m() -> Command {
    Command::new(env!("CARGO_BIN_EXE_f2m"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("f2m-receive-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Pose `i`: every 3rd with rotations, every 4th with betas; exact binary fractions.
fn pose(i: u32, ts_capture_ns: u64) -> Message {
    let mut joints_in_head_m = [[0.0f32; 3]; 24];
    for (j, p) in joints_in_head_m.iter_mut().enumerate() {
        *p = [
            i as f32 / 8.0,
            -(j as f32) / 16.0,
            0.125 + j as f32 / 1024.0,
        ];
    }
    Message::Pose(LinkPose {
        ts_capture_ns,
        confidence: (i % 5) as f32 / 4.0 * 0.5,
        joints_in_head_m,
        rotations: (i % 3 == 0).then_some([[0.0, 0.0, 0.6, 0.8]; 24]),
        betas: (i % 4 == 0).then_some([0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8, 0.9, -1.0]),
        root_relative: false,
        in_view_mask: (i % 2 == 0).then_some(0x00ff_00ff),
    })
}

fn bytes_of(repr: &Repr) -> Vec<u8> {
    let mut buf = [0u8; MAX_PACKET_LEN];
    repr.write_to(&mut buf).to_vec()
}

/// Waits for the child to exit (killing it after `limit`) and returns (status, stdout).
fn finish(mut child: Child, limit: Duration) -> (std::process::ExitStatus, String) {
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut stdout = String::new();
            child
                .stdout
                .take()
                .unwrap()
                .read_to_string(&mut stdout)
                .unwrap();
            return (status, stdout);
        }
        if t0.elapsed() > limit {
            child.kill().unwrap();
            panic!("f2m receive did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Reads stderr on a thread; returns the first line (the address) and the rest later.
fn spawn_stderr_reader(child: &mut Child) -> (String, mpsc::Receiver<String>) {
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            if tx.send(line.unwrap_or_default()).is_err() {
                break;
            }
        }
    });
    let first = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("no output from f2m receive");
    (first, rx)
}

fn check_line(line: &Value, repr: &Repr) {
    let Message::Pose(p) = &repr.message else {
        panic!("not a pose")
    };
    assert_eq!(line["seq"], repr.sequence);
    assert_eq!(line["ts_capture_ns"], p.ts_capture_ns);
    assert_eq!(line["ts_emit_ns"], repr.ts_emit_ns);
    assert_eq!(line["confidence"].as_f64().unwrap() as f32, p.confidence);
    let joints = line["joints_in_head_m"].as_array().unwrap();
    assert_eq!(joints.len(), 24);
    for (j, xyz) in joints.iter().enumerate() {
        let xyz: Vec<f32> = xyz
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(xyz, p.joints_in_head_m[j]);
    }
    match &p.rotations {
        Some(r) => {
            let got: Vec<f32> = line["rotations"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|q| {
                    q.as_array()
                        .unwrap()
                        .iter()
                        .map(|c| c.as_f64().unwrap() as f32)
                })
                .collect();
            assert_eq!(got, r.iter().flatten().copied().collect::<Vec<_>>());
        }
        None => assert!(line.get("rotations").is_none()),
    }
    match &p.betas {
        Some(b) => {
            let got: Vec<f32> = line["betas"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| c.as_f64().unwrap() as f32)
                .collect();
            assert_eq!(got, b.to_vec());
        }
        None => assert!(line.get("betas").is_none()),
    }
}

#[test]
fn udp_end_to_end() {
    let dir = scratch("udp");
    let out = dir.join("poses.jsonl");
    let mut child = f2m()
        .args([
            "receive",
            "--udp",
            "127.0.0.1:0",
            "--count",
            "42",
            "--timeout",
            "60",
            "--every",
            "0.05",
            "--out",
        ])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (first, stderr) = spawn_stderr_reader(&mut child);
    let addr = first
        .strip_prefix("listening on udp ")
        .unwrap_or_else(|| panic!("first line: {first}"));
    let mut link = UdpLink::connect(addr).unwrap();

    let mut poses = Vec::new();
    let mut seq = 0u32;
    let mut send = |link: &mut UdpLink, message: Message| -> Repr {
        let now = monotonic_now_ns();
        let repr = Repr {
            sequence: seq,
            ts_emit_ns: now,
            message,
        };
        seq += 1;
        link.send_repr(&repr).unwrap();
        std::thread::sleep(Duration::from_millis(2));
        repr
    };
    for i in 0..40u32 {
        let repr = send(&mut link, pose(i, monotonic_now_ns() - 3_000_000));
        poses.push(repr);
        if i == 10 {
            // A corrupted copy and a duplicate of a packet already sent.
            let mut bytes = bytes_of(&poses[5]);
            bytes[100] ^= 0x10;
            link.send_raw(5, &bytes).unwrap();
            link.send_raw(5, &bytes_of(&poses[5])).unwrap();
        }
        if i == 20 {
            send(
                &mut link,
                Message::Heartbeat(Heartbeat {
                    frames_captured: 21,
                    frames_dropped: 1,
                    uptime_ns: 2_500_000_000,
                }),
            );
        }
        if i == 30 {
            send(
                &mut link,
                Message::Status(Status {
                    state: TrackingState::NoCamera,
                    code: 19,
                    frames_captured: 31,
                    dropped_stale: 4,
                    dropped_corrupt: 1,
                    camera_reopens: 2,
                }),
            );
        }
    }
    let (status, stdout) = finish(child, Duration::from_secs(60));
    let stderr: Vec<String> = stderr.try_iter().collect();
    assert!(
        status.success(),
        "exit {status:?}\nstdout:\n{stdout}\nstderr:\n{}",
        stderr.join("\n")
    );
    assert!(
        stdout.contains("received 42 packets (40 poses, 1 heartbeats, 1 status)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("gaps 0, corrupt 1, duplicates 1, reordered 0"),
        "{stdout}"
    );
    assert!(
        stdout.contains("end-to-end latency (now - ts_capture_ns, CLOCK_MONOTONIC): p50 "),
        "{stdout}"
    );
    assert!(!stdout.contains("warning"), "{stdout}");
    assert!(stderr.iter().any(|l| l.starts_with("heartbeat seq 21: uptime 2.5 s, frames captured 21, dropped 1")), "{stderr:?}");
    assert!(
        stderr
            .iter()
            .any(|l| l.starts_with("status seq 32: no camera (code 19)")),
        "{stderr:?}"
    );
    assert!(
        stderr
            .iter()
            .any(|l| l.starts_with("corrupt: ") && l.contains("crc32")),
        "{stderr:?}"
    );
    assert!(
        stderr.iter().any(|l| l.contains("packets/s, received")),
        "no progress line: {stderr:?}"
    );

    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 40);
    for (line, repr) in lines.iter().zip(&poses) {
        check_line(line, repr);
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn udp_no_packets_is_an_error() {
    let output = f2m()
        .args(["receive", "--udp", "127.0.0.1:0", "--timeout", "0.3"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("error: no packets arrived on udp 127.0.0.1:")
            && stderr.contains("within 0.3 s"),
        "{stderr}"
    );
}

#[test]
fn serial_file_of_cobs_frames() {
    let dir = scratch("serial");
    let capture = dir.join("ttyS1.bin");
    let out = dir.join("poses.jsonl");
    // 30 poses written with short writes; garbage after the 10th, a cut frame after the
    // 20th (its delimiter lost: it swallows the 21st), and a cut frame at the very end.
    let mut writer = FramedWriter::new(TrickleSink::new(9, 7));
    let mut sent = Vec::new();
    for i in 0..30u32 {
        let repr = Repr {
            sequence: 1000 + i,
            ts_emit_ns: 10_000 + u64::from(i),
            message: pose(i, u64::from(i)),
        };
        writer.send_repr(&repr).unwrap();
        sent.push(repr);
        if i == 9 {
            writer
                .inner_mut()
                .data
                .extend_from_slice(b"\x00login: root\r\n\x00");
        }
        if i == 19 {
            let cut = bytes_of(&sent[0]);
            writer
                .inner_mut()
                .data
                .extend_from_slice(&cut[..50].iter().map(|b| b | 1).collect::<Vec<_>>());
        }
    }
    writer
        .inner_mut()
        .data
        .extend_from_slice(&[0x21, 0x22, 0x23]);
    std::fs::write(&capture, &writer.into_inner().data).unwrap();

    let output = f2m()
        .arg("receive")
        .arg("--serial-file")
        .arg(&capture)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("received 29 packets (29 poses, 0 heartbeats, 0 status)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("gaps 1, corrupt 2, duplicates 0"),
        "{stdout}"
    );
    assert!(!stdout.contains("end-to-end"), "{stdout}");
    assert!(
        stderr.contains("3 bytes at the end without a 0x00 delimiter"),
        "{stderr}"
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let expected: Vec<&Repr> = sent.iter().filter(|r| r.sequence != 1020).collect();
    assert_eq!(lines.len(), expected.len());
    for (line, repr) in lines.iter().zip(expected) {
        check_line(line, repr);
    }

    // Nothing but garbage: exit 1, naming the file.
    std::fs::write(&capture, b"\x00hello\x00world\x00").unwrap();
    let output = f2m()
        .arg("receive")
        .arg("--serial-file")
        .arg(&capture)
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("no valid packet in")
            && stderr.contains("ttyS1.bin")
            && stderr.contains("2 corrupt frames"),
        "{stderr}"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn sigterm_ends_listening_with_every_pose_written() {
    let dir = scratch("sigterm");
    let out = dir.join("poses.jsonl");
    let mut child = f2m()
        .args(["receive", "--udp", "127.0.0.1:0", "--timeout", "60", "--every", "0", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (first, _stderr) = spawn_stderr_reader(&mut child);
    let addr = first.strip_prefix("listening on udp ").unwrap_or_else(|| panic!("first line: {first}"));
    let mut link = UdpLink::connect(addr).unwrap();
    for i in 0..5u32 {
        let repr = Repr { sequence: i, ts_emit_ns: monotonic_now_ns(), message: pose(i, monotonic_now_ns()) };
        link.send_repr(&repr).unwrap();
    }
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: signalling our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) }, 0);
    let (status, stdout) = finish(child, Duration::from_secs(10));
    assert!(status.success(), "exit after SIGTERM: {status:?}\n{stdout}");
    assert!(stdout.contains("5 poses"), "summary printed: {stdout}");
    let lines = std::fs::read_to_string(&out).unwrap();
    assert_eq!(lines.lines().count(), 5, "every received pose flushed to --out");
}
