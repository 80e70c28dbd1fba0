//! fish2meshd with `--link vmc:` and `--link vrchat:` on loopback, decoded with `rosc`:
//! one VMC bundle per pose (OK with tracking status 1, T, Root/Pos, 22 bones), a status
//! bundle at start and shutdown; VRChat's 18 messages per pose; a non-loopback address
//! refused unless the config allows it; the example config parses.

use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use f2m_runtime::link::osc::rosc::{self, OscPacket, OscType};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn daemon(link: &str, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .arg("--source")
        .arg(format!("recording:{}", root().join("tests/fixtures/replay_small.f2mrec").display()))
        .args(["--link", link, "--model"])
        .arg(root().join("tests/fixtures/replay_linear.onnx"))
        .args(["--tables", "build", "--no-pace"])
        .args(extra)
        .output()
        .unwrap()
}

fn collect(sock: &UdpSocket) -> Vec<OscPacket> {
    sock.set_read_timeout(Some(Duration::from_millis(300))).unwrap();
    let mut buf = [0u8; 65536];
    let mut out = Vec::new();
    // Bounded: everything was sent before the daemon exited.
    for _ in 0..10_000 {
        match sock.recv(&mut buf) {
            Ok(n) => out.push(rosc::decoder::decode_udp(&buf[..n]).expect("valid OSC").1),
            Err(_) => break,
        }
    }
    out
}

#[test]
fn vmc_link_sends_a_bundle_per_pose_and_status() {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let link = format!("vmc:127.0.0.1:{}", sock.local_addr().unwrap().port());
    let out = daemon(&link, &["--frames", "4"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let packets = collect(&sock);
    let (mut poses, mut statuses) = (0, 0);
    for p in &packets {
        let OscPacket::Bundle(b) = p else { panic!("VMC sends bundles") };
        let addrs: Vec<&str> = b.content.iter().map(|c| match c { OscPacket::Message(m) => m.addr.as_str(), _ => "bundle" }).collect();
        let OscPacket::Message(ok) = &b.content[0] else { panic!() };
        assert_eq!(ok.addr, "/VMC/Ext/OK");
        assert_eq!(&addrs[1], &"/VMC/Ext/T");
        if addrs.len() == 2 {
            statuses += 1;
            // A recording source is "tracking" throughout.
            assert_eq!(ok.args[3], OscType::Int(1));
        } else {
            assert_eq!(addrs.len(), 25, "{addrs:?}");
            assert_eq!(addrs[2], "/VMC/Ext/Root/Pos");
            assert!(addrs[3..].iter().all(|a| *a == "/VMC/Ext/Bone/Pos"));
            poses += 1;
        }
    }
    assert_eq!(poses, 4, "{stderr}");
    assert!(statuses >= 2, "a status at start and one at shutdown: {statuses}");
}

#[test]
fn vrchat_link_sends_the_trackers() {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let link = format!("vrchat:127.0.0.1:{}", sock.local_addr().unwrap().port());
    let out = daemon(&link, &["--frames", "3", "--filter", "off"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let packets = collect(&sock);
    assert_eq!(packets.len(), 3 * 18);
    for p in &packets {
        let OscPacket::Message(m) = p else { panic!("VRChat gets messages") };
        assert!(m.addr.starts_with("/tracking/trackers/"), "{}", m.addr);
        assert_eq!(m.args.len(), 3);
        assert!(m.args.iter().all(|a| matches!(a, OscType::Float(f) if f.is_finite())));
    }
}

#[test]
fn non_loopback_osc_is_refused_unless_configured() {
    let out = daemon("vmc:192.0.2.10:39539", &["--frames", "1"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("not a loopback address") && stderr.contains("allow_remote_osc"), "{stderr}");
    // The example config parses (it has every key); its link is overridden here.
    let dir = std::env::temp_dir().join(format!("fish2meshd_osc_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let example = std::fs::read_to_string(root().join("firmware/fish2meshd.example.toml")).unwrap();
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, format!("{example}\n")).unwrap();
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let link = format!("vrchat:127.0.0.1:{}", sock.local_addr().unwrap().port());
    let out = daemon(&link, &["--frames", "1", "--config", cfg.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the example config: {stderr}");
    // A bad tracker map names the key.
    std::fs::write(&cfg, "[vrchat]\ntrackers = \"hip=9\"\n").unwrap();
    let out = daemon(&link, &["--frames", "1", "--config", cfg.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("[vrchat] trackers"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
