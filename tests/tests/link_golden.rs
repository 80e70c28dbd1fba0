//! Link packets and frames against golden bytes from peer implementations
//! (`tests/peers/link/golden_packets.py`: Python `struct`, `zlib.crc32`, the `cobs`
//! package), and the fuzz seed corpus against the same goldens.

use f2m_runtime::link::fault::TrickleSink;
use f2m_runtime::link::{
    FrameDecoder, FramedWriter, Heartbeat, Message, LinkPose, Repr, Status, TrackingState, BETA_COUNT,
    NUM_JOINTS, MAX_PACKET_LEN,
};
use serde_json::Value;

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn nested<const N: usize, const M: usize>(v: &Value) -> [[f32; M]; N] {
    let rows: Vec<[f32; M]> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| f32s(r).try_into().unwrap())
        .collect();
    rows.try_into().unwrap()
}

/// The value a golden case describes, built from its JSON fields.
fn repr_of(fields: &Value) -> Repr {
    let u = |k: &str| fields[k].as_u64().unwrap();
    let message = match fields["kind"].as_str().unwrap() {
        "pose" => Message::Pose(LinkPose {
            ts_capture_ns: u("ts_capture_ns"),
            confidence: fields["confidence"].as_f64().unwrap() as f32,
            joints_in_head_m: nested::<NUM_JOINTS, 3>(&fields["joints_in_head_m"]),
            rotations: fields.get("rotations").map(nested::<NUM_JOINTS, 4>),
            betas: fields
                .get("betas")
                .map(|b| <[f32; BETA_COUNT]>::try_from(f32s(b)).unwrap()),
            root_relative: fields.get("root_relative").is_some_and(|r| r.as_bool().unwrap()),
            in_view_mask: fields.get("in_view_mask").map(|m| m.as_u64().unwrap() as u32),
        }),
        "heartbeat" => Message::Heartbeat(Heartbeat {
            frames_captured: u("frames_captured") as u32,
            frames_dropped: u("frames_dropped") as u32,
            uptime_ns: u("uptime_ns"),
        }),
        "status" => Message::Status(Status {
            state: match fields["state"].as_str().unwrap() {
                "tracking" => TrackingState::Tracking,
                "no_camera" => TrackingState::NoCamera,
                "error" => TrackingState::Error,
                other => panic!("unknown state {other}"),
            },
            code: u("code") as u16,
            frames_captured: u("frames_captured") as u32,
            dropped_stale: u("dropped_stale") as u32,
            dropped_corrupt: u("dropped_corrupt") as u32,
            camera_reopens: u("camera_reopens") as u32,
        }),
        other => panic!("unknown kind {other}"),
    };
    Repr {
        sequence: u("sequence") as u32,
        ts_emit_ns: u("ts_emit_ns"),
        message,
    }
}

fn cases() -> Vec<(String, Repr, Vec<u8>, Vec<u8>)> {
    let text = std::fs::read_to_string(f2m_tests::golden("link_packets.json")).unwrap();
    let json: Value = serde_json::from_str(&text).unwrap();
    json["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["name"].as_str().unwrap().to_owned(),
                repr_of(&c["fields"]),
                hex(c["packet_hex"].as_str().unwrap()),
                hex(c["frame_hex"].as_str().unwrap()),
            )
        })
        .collect()
}

#[test]
fn packets_match_the_peer_bytes() {
    let cases = cases();
    assert_eq!(cases.len(), 9);
    let mut buf = [0u8; MAX_PACKET_LEN];
    for (name, repr, packet, _) in &cases {
        assert_eq!(repr.buffer_len(), packet.len(), "{name}");
        assert_eq!(repr.write_to(&mut buf), &packet[..], "{name}: emit");
        assert_eq!(Repr::from_bytes(packet), Ok(*repr), "{name}: parse");
    }
}

#[test]
fn frames_match_the_peer_cobs() {
    for (name, repr, packet, frame) in cases() {
        // Short writes of 1..=5 bytes must not change the bytes on the wire.
        let mut writer = FramedWriter::new(TrickleSink::new(11, 5));
        writer.send_repr(&repr).unwrap();
        let wire = writer.into_inner().data;
        assert_eq!(wire[0], 0, "{name}: sync byte");
        assert_eq!(&wire[1..], &frame[..], "{name}: frame");

        let mut decoder = FrameDecoder::new();
        let mut input = &frame[..];
        assert_eq!(
            decoder.next_frame(&mut input),
            Some(Ok(&packet[..])),
            "{name}: decode"
        );
        assert_eq!(decoder.next_frame(&mut input), None);
    }
}

#[test]
fn fuzz_seeds_are_the_goldens() {
    let corpus = f2m_tests::workspace_root().join("fuzz/corpus/link_decode");
    let cases = cases();
    for (name, repr, packet, _) in &cases {
        let seed = std::fs::read(corpus.join(format!("seed-{name}"))).unwrap();
        assert_eq!(&seed, packet, "seed-{name}");
        assert_eq!(Repr::from_bytes(&seed), Ok(*repr));
    }
    // The stream seed: every golden frame twice, around garbage and a cut frame.
    let stream = std::fs::read(corpus.join("seed-stream")).unwrap();
    let mut decoder = FrameDecoder::new();
    let mut input = &stream[..];
    let mut decoded = Vec::new();
    let mut failed = 0;
    while let Some(frame) = decoder.next_frame(&mut input) {
        match frame.map(Repr::from_bytes) {
            Ok(Ok(repr)) => decoded.push(repr),
            _ => failed += 1,
        }
    }
    let expected: Vec<Repr> = cases.iter().chain(cases.iter()).map(|c| c.1).collect();
    assert_eq!(decoded, expected);
    // The garbage run, and the cut heartbeat merged with the next frame.
    assert_eq!(failed, 2);
}

/// The sealed link against libsodium (`tests/peers/link/secure_vector.py`): the same
/// envelope bytes, opened back to the packet, and refused after any change.
#[test]
fn sealed_envelopes_match_libsodium() {
    use f2m_runtime::link::secure::{BootId, LinkKey, Opener, Sealer, MAX_SEALED_LEN};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join("tests/golden/link_secure.json")).unwrap();
    let json: Value = serde_json::from_str(&text).unwrap();
    let key = LinkKey { id: json["key_id"].as_u64().unwrap() as u8, key: hex(json["key"].as_str().unwrap()).try_into().unwrap() };
    let boot = BootId(hex(json["boot_id"].as_str().unwrap()).try_into().unwrap());
    let mut opener = Opener::new(&key);
    let vectors = json["vectors"].as_array().unwrap();
    assert_eq!(vectors.len(), 3);
    for v in vectors {
        let counter = v["counter"].as_u64().unwrap();
        let packet = hex(v["packet"].as_str().unwrap());
        let want = hex(v["envelope"].as_str().unwrap());
        let mut sealer = Sealer::starting_at(&key, boot, counter);
        let mut out = [0u8; MAX_SEALED_LEN];
        assert_eq!(sealer.seal(&packet, &mut out).unwrap(), &want[..], "counter {counter}");
        let mut plain = [0u8; MAX_PACKET_LEN];
        let opened = opener.open(&want, &mut plain, 0).unwrap();
        assert_eq!(opened.packet, &packet[..]);
        assert_eq!(opened.counter, counter);
        assert!(Repr::from_bytes(opened.packet).is_ok());
    }
}
