//! Every parser of outside bytes under a deterministic mutation run on the stable
//! toolchain: the bodies of the cargo-fuzz targets (`f2m_runtime::fuzzing`, run
//! coverage-guided with `cargo +nightly fuzz run <target>`) fed committed seeds and
//! thousands of mutations of them (bit flips, byte overwrites with boundary values,
//! truncation, duplication, length fields bumped). Nothing may panic; each target's
//! execution count is printed (the CI log shows it).

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn read(p: &str) -> Vec<u8> {
    std::fs::read(root().join(p)).unwrap_or_else(|e| panic!("{p}: {e}"))
}

use f2m_tests::Rng;

fn mutate(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = b.len().max(1);
        match rng.below(7) {
            0 => {
                let i = rng.below(len);
                if let Some(x) = b.get_mut(i) {
                    *x ^= 1 << rng.below(8);
                }
            }
            1 => {
                let i = rng.below(len);
                let v = [0x00, 0xff, 0x7f, 0x80, 0x01][rng.below(5)];
                if let Some(x) = b.get_mut(i) {
                    *x = v;
                }
            }
            2 => b.truncate(rng.below(len)),
            3 => {
                let i = rng.below(len);
                let j = (i + 1 + rng.below(64)).min(b.len());
                let chunk = b.get(i..j).unwrap_or(&[]).to_vec();
                b.splice(i.min(b.len())..i.min(b.len()), chunk);
            }
            4 => {
                // A little-endian u32 "length" somewhere set huge.
                let i = rng.below(len);
                let v = [u32::MAX, 0x7fff_ffff, 1 << 31, 0x1000_0000][rng.below(4)];
                for (k, byte) in v.to_le_bytes().iter().enumerate() {
                    if let Some(x) = b.get_mut(i + k) {
                        *x = *byte;
                    }
                }
            }
            5 => {
                let n = rng.below(16);
                for _ in 0..n {
                    b.push(rng.next() as u8);
                }
            }
            _ => {
                // Text seeds: replace a digit run with a huge or odd number.
                let i = rng.below(len);
                let word = ["99999999999", "-1", "nan", "inf", "1e308", "0", "\u{0}"][rng.below(7)];
                let at = i.min(b.len());
                b.splice(at..at, word.bytes());
            }
        }
    }
    b
}

fn run(name: &str, seeds: &[Vec<u8>], n: usize, body: fn(&[u8])) {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ name.len() as u64);
    let t0 = std::time::Instant::now();
    let mut execs = 0usize;
    for s in seeds {
        body(s);
        execs += 1;
    }
    for i in 0..n {
        let s = &seeds[i % seeds.len()];
        let m = mutate(s, &mut rng);
        body(&m);
        execs += 1;
    }
    eprintln!("fuzz {name}: {execs} executions in {:.2} s, no crash", t0.elapsed().as_secs_f64());
}

#[test]
fn secure_envelope_and_key_file() {
    let json: serde_json::Value = serde_json::from_str(&String::from_utf8(read("tests/golden/link_secure.json")).unwrap()).unwrap();
    let hex = |s: &str| (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect::<Vec<u8>>();
    let mut seeds: Vec<Vec<u8>> = json["vectors"].as_array().unwrap().iter().map(|v| hex(v["envelope"].as_str().unwrap())).collect();
    seeds.push(b"f2m-link-key v1\nid = 3\nkey = 4242424242424242424242424242424242424242424242424242424242424242\n".to_vec());
    run("secure_open", &seeds, 200_000, f2m_runtime::fuzzing::secure_open);
}

#[test]
fn tables() {
    let seeds = vec![read("tests/fixtures/tables_tiny/remap.f2mt"), read("tests/fixtures/tables_tiny/epe.f2mt"), read("models/edge/tables/epe_index.f2mt")];
    run("table", &seeds, 30_000, f2m_runtime::fuzzing::table);
}

#[test]
fn calibrations() {
    let seeds: Vec<Vec<u8>> = ["calib/default.toml", "calib/headset_ocam.toml", "calib/headset_opencv.toml", "calib/kannala_brandt_example.toml", "calib/opencv_fisheye_example.yaml", "calib/ocam_example_calib_results.txt"]
        .iter()
        .map(|p| read(p))
        .collect();
    run("calibration", &seeds, 200_000, f2m_runtime::fuzzing::calibration);
}

#[test]
fn decoder_blob() {
    run("decoder_blob", &[read("models/body/open_body.f2mj")], 200_000, f2m_runtime::fuzzing::decoder_blob);
}

#[test]
fn packets() {
    let seeds: Vec<Vec<u8>> = std::fs::read_dir(root().join("fuzz/corpus/link_decode"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("seed-"))
        .map(|e| std::fs::read(e.path()).unwrap())
        .collect();
    assert!(!seeds.is_empty());
    run("packet", &seeds, 200_000, f2m_runtime::fuzzing::packet);
}

/// The committed seeds of a cargo-fuzz target (`fuzz/corpus/<target>/seed-*`, regression
/// inputs among them).
fn corpus(target: &str) -> Vec<Vec<u8>> {
    let dir = root().join("fuzz/corpus").join(target);
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("seed-")))
        .collect();
    paths.sort();
    assert!(!paths.is_empty(), "{}: no seeds", dir.display());
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

#[test]
fn recordings() {
    let mut seeds = corpus("recording_reader");
    seeds.push(read("tests/fixtures/replay_small.f2mrec"));
    run("recording_reader", &seeds, 20_000, f2m_runtime::fuzzing::recording_reader);
}

#[test]
fn body_model_npz() {
    run("npz", &corpus("npz"), 40_000, f2m_runtime::fuzzing::npz);
}

#[test]
fn daemon_config() {
    run("config", &corpus("config"), 200_000, f2m_runtime::fuzzing::config);
}

#[test]
fn ground_truth_json_lines() {
    run("gt_json", &corpus("gt_json"), 200_000, f2m_runtime::fuzzing::gt_json);
}

#[test]
fn image_import() {
    run("image_import", &corpus("image_import"), 100_000, f2m_runtime::fuzzing::image_import);
}

#[test]
fn every_fuzz_target_has_a_seed_corpus_and_a_run_here() {
    // A target added to fuzz/Cargo.toml without seeds or without a stable run here fails.
    let manifest = String::from_utf8(read("fuzz/Cargo.toml")).unwrap();
    let this = String::from_utf8(read("tests/tests/parsers_mutate.rs")).unwrap();
    let names: Vec<&str> = manifest
        .lines()
        .filter_map(|l| l.strip_prefix("name = \"")?.strip_suffix('"'))
        .filter(|n| *n != "f2m-fuzz")
        .collect();
    assert!(names.len() >= 10, "{names:?}");
    for n in names {
        assert!(!corpus(n).is_empty());
        let runs_here = this.contains(&format!("fuzzing::{n})")) || (n == "link_decode" && this.contains("fuzzing::packet)"))
            ;
        assert!(runs_here, "fuzz target {n}: no stable mutation run in parsers_mutate.rs");
    }
}
