//! The `.f2mrec` container: round trip, crash safety (torn tails at every byte),
//! per-frame corruption, append after reopen, header errors, a no-allocation read loop,
//! a deterministic mutation run (no panics), and the committed fixture.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use f2m_runtime::recording::{
    gt_flags, FrameError, FrameLayout, GroundTruth, Header, NewFrame, OpenError, PixelFormat,
    Reader, SyncPolicy, TailReason, Writer, WriterOptions,
};

// ---- counting allocator (per thread, only while armed) ----
struct Counting;
thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static A: Counting = Counting;

fn count_allocs(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    COUNT.with(|c| c.get())
}

// ---- deterministic test content ----
const CALIB: &str =
    "# test lens\nmodel = \"equidistant\"\nwidth_px = 8\nheight_px = 4\nf_px = 2.5\n";

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("f2m-recording-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn layout_for(i: u32) -> FrameLayout {
    match i % 4 {
        0 => FrameLayout {
            pixel_format: PixelFormat::Yuyv,
            width_px: 8,
            height_px: 4,
            stride_bytes: 18,
        },
        1 => FrameLayout {
            pixel_format: PixelFormat::Grey,
            width_px: 6,
            height_px: 3,
            stride_bytes: 6,
        },
        2 => FrameLayout {
            pixel_format: PixelFormat::Rgb24,
            width_px: 4,
            height_px: 3,
            stride_bytes: 12,
        },
        _ => FrameLayout {
            pixel_format: PixelFormat::Mjpeg,
            width_px: 16,
            height_px: 8,
            stride_bytes: 0,
        },
    }
}

fn payload_for(i: u32) -> Vec<u8> {
    let l = layout_for(i);
    let n = match l.pixel_format {
        PixelFormat::Mjpeg => 40 + (i as usize % 7),
        _ => (l.stride_bytes * l.height_px) as usize,
    };
    (0..n)
        .map(|k| ((i as usize * 31 + k * 7 + 3) % 251) as u8)
        .collect()
}

fn gt_for(i: u32) -> Option<GroundTruth> {
    if i % 3 == 2 {
        return None;
    }
    let f = i as f32;
    let mut g = GroundTruth {
        subject_id: 100 + i,
        flags: gt_flags::MOUNT_KNOWN,
        ..Default::default()
    };
    for (k, b) in g.betas.iter_mut().enumerate() {
        *b = f * 0.1 + k as f32;
    }
    for j in 0..24 {
        g.pose_axis_angle[j] = [f + j as f32 * 0.01, -(j as f32), 0.5];
        g.joints_in_cam_m[j] = [j as f32 * 0.02, 0.3 + f * 0.001, 0.7];
        g.joints_2d_px[j] = [j as f32 * 10.0 + f, 5.0 * j as f32];
    }
    g.transl_m = [0.01 * f, 0.2, 0.9];
    g.cam_from_head = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.05],
        [0.0, 1.0, 0.0, 0.1 + f],
    ];
    g.in_image = 0x00ff_ff00 | i;
    g.visible = 0x0000_ff00 | i;
    Some(g)
}

fn ts_for(i: u32) -> u64 {
    1_000_000_000 + u64::from(i) * 33_333_333
}

fn header() -> Header {
    Header::new(CALIB)
        .with_meta("producer", "f2m-tests")
        .with_meta("split", "val")
        .with_meta("synth_seed", "7")
}

fn write_frames(w: &mut Writer, range: std::ops::Range<u32>) {
    for i in range {
        let payload = payload_for(i);
        let g = gt_for(i);
        let idx = w
            .write_frame(&NewFrame {
                v4l2_sequence: 10 + 2 * i,
                ts_capture_ns: ts_for(i),
                layout: layout_for(i),
                payload: &payload,
                ground_truth: g.as_ref(),
            })
            .unwrap();
        assert_eq!(idx, i);
    }
}

fn make(path: &Path, n: u32, finish: bool) -> Vec<u8> {
    let opts = WriterOptions {
        sync: SyncPolicy::OnClose,
        write_index: true,
    };
    let mut w = Writer::create(path, &header(), opts).unwrap();
    write_frames(&mut w, 0..n);
    if finish {
        w.finish().unwrap();
    } else {
        drop(w);
    }
    std::fs::read(path).unwrap()
}

fn check_frame(r: &mut Reader<impl std::io::Read + std::io::Seek>, i: u32, buf: &mut Vec<u8>) {
    let f = r
        .read_frame(i, buf)
        .unwrap_or_else(|e| panic!("frame {i}: {e}"));
    assert_eq!(f.meta.index, i);
    assert_eq!(f.meta.v4l2_sequence, 10 + 2 * i);
    assert_eq!(f.meta.ts_capture_ns, ts_for(i));
    assert_eq!(f.meta.layout, layout_for(i));
    assert_eq!(f.payload, &payload_for(i)[..]);
    assert_eq!(f.ground_truth, gt_for(i));
}

fn open_bytes(b: &[u8]) -> Result<Reader<Cursor<&[u8]>>, OpenError> {
    Reader::from_reader(Cursor::new(b), "mem.f2mrec")
}

// ---- tests ----

#[test]
fn round_trip_with_and_without_index() {
    for finish in [true, false] {
        let p = tmp(&format!("rt-{finish}.f2mrec"));
        make(&p, 11, finish);
        let mut r = Reader::open(&p).unwrap();
        assert_eq!(r.report().indexed, finish);
        assert_eq!(r.report().truncated_tail, None);
        assert!(r.report().damaged.is_empty());
        assert_eq!(r.frame_count(), 11);
        assert_eq!(r.calibration_toml(), CALIB);
        assert_eq!(r.header().meta("split"), Some("val"));
        assert_eq!(r.header().metadata.len(), 3);
        let mut buf = Vec::new();
        // Random access, backwards.
        for i in (0..11).rev() {
            check_frame(&mut r, i, &mut buf);
        }
        // Sequential.
        let mut it = r.frames(false);
        let mut n = 0;
        while let Some(f) = it.next_frame() {
            let f = f.unwrap();
            assert_eq!(f.payload, &payload_for(n)[..]);
            n += 1;
        }
        assert_eq!(n, 11);
        let metas: Vec<_> = r.metas().map(|m| m.unwrap().ts_capture_ns).collect();
        assert_eq!(metas, (0..11).map(ts_for).collect::<Vec<_>>());
        assert!(matches!(
            r.read_frame(11, &mut buf),
            Err(FrameError::OutOfRange {
                index: 11,
                frame_count: 11,
                ..
            })
        ));
    }
}

#[test]
fn empty_recording_round_trips() {
    let p = tmp("empty.f2mrec");
    make(&p, 0, true);
    let r = Reader::open(&p).unwrap();
    assert_eq!(r.frame_count(), 0);
    assert!(r.report().indexed);
    make(&p, 0, false);
    assert_eq!(Reader::open(&p).unwrap().frame_count(), 0);
}

#[test]
fn read_loop_allocates_nothing_after_warm_up() {
    let p = tmp("alloc.f2mrec");
    make(&p, 8, true);
    let mut r = Reader::open(&p).unwrap();
    let mut buf = Vec::with_capacity(4096);
    let mut sum = 0u64;
    let n = count_allocs(|| {
        for _ in 0..3 {
            for i in 0..8 {
                let f = r.read_frame(i, &mut buf).unwrap();
                sum += f.payload.len() as u64 + f.ground_truth.map_or(0, |g| g.subject_id as u64);
                sum += r.read_meta(i).unwrap().payload_len as u64;
            }
        }
    });
    assert!(sum > 0);
    assert_eq!(n, 0, "read_frame/read_meta allocated {n} times");
    // The counter sees allocations: a cold buffer allocates.
    let cold = count_allocs(|| {
        let mut fresh = Vec::new();
        r.read_frame(0, &mut fresh).unwrap();
    });
    assert!(cold > 0);
}

#[test]
fn cut_at_every_byte_of_the_last_frame_keeps_earlier_frames() {
    let n = 5;
    let p = tmp("torn-src.f2mrec");
    let full = make(&p, n, true);
    let r = Reader::open(&p).unwrap();
    let last_start = r.offsets()[n as usize - 1] as usize;
    let index_start = r.report().frames_end as usize;
    drop(r);
    let mut buf = Vec::new();
    let mut checked = 0;
    for cut in last_start..full.len() {
        let bytes = &full[..cut];
        let mut r = open_bytes(bytes).unwrap_or_else(|e| panic!("cut {cut}: {e}"));
        let (frames, tail_at) = if cut < index_start {
            (n - 1, last_start)
        } else {
            (n, index_start)
        };
        assert_eq!(r.frame_count(), frames, "cut at {cut}");
        let tail = r.report().truncated_tail;
        if cut == tail_at {
            assert_eq!(
                tail, None,
                "cut at {cut}: a clean record boundary is no tail"
            );
        } else {
            let t = tail.unwrap_or_else(|| panic!("cut at {cut}: no tail reported"));
            assert_eq!(t.offset, tail_at as u64, "cut at {cut}");
            assert!(
                t.to_string()
                    .starts_with(&format!("truncated tail at byte {tail_at}")),
                "{t}"
            );
            if cut < index_start {
                let want_header = cut - last_start < 52;
                assert_eq!(
                    matches!(t.reason, TailReason::CutHeader),
                    want_header,
                    "cut {cut}: {:?}",
                    t.reason
                );
            } else if cut - index_start >= 4 {
                assert_eq!(t.reason, TailReason::CutIndex, "cut {cut}");
            }
        }
        for i in 0..frames {
            check_frame(&mut r, i, &mut buf);
        }
        checked += 1;
    }
    assert_eq!(checked, full.len() - last_start);
    // Every cut inside the file header is an open error, never a panic.
    let hl = Reader::open(&p).unwrap().header().header_len as usize;
    for cut in 0..hl {
        assert!(
            open_bytes(&full[..cut]).is_err(),
            "cut {cut} inside the header opened"
        );
    }
}

#[test]
fn garbage_tail_after_a_crash_is_reported() {
    let p = tmp("garbage.f2mrec");
    let mut b = make(&p, 3, false);
    let end = b.len();
    b.extend_from_slice(&[0u8; 4096]); // a power loss can leave zero-filled blocks
    let mut r = open_bytes(&b).unwrap();
    assert_eq!(r.frame_count(), 3);
    let t = r.report().truncated_tail.unwrap();
    assert_eq!((t.offset, t.reason), (end as u64, TailReason::Garbage));
    let mut buf = Vec::new();
    for i in 0..3 {
        check_frame(&mut r, i, &mut buf);
    }
}

/// Flips one byte at each of `offsets` (one at a time) in frame `victim` and checks that
/// exactly that frame fails and every other frame reads.
fn flip_and_check(full: &[u8], victim: u32, n: u32, offsets: impl Iterator<Item = usize>) -> usize {
    let mut buf = Vec::new();
    let mut tried = 0;
    for at in offsets {
        let mut b = full.to_vec();
        b[at] ^= 0x5A;
        let mut r = open_bytes(&b).unwrap_or_else(|e| panic!("flip at {at}: {e}"));
        assert_eq!(r.frame_count(), n, "flip at {at}: {:?}", r.report());
        for i in 0..n {
            let res = r.read_frame(i, &mut buf);
            if i == victim {
                match res {
                    Err(FrameError::Corrupt {
                        index,
                        offset,
                        stored_crc,
                        computed_crc,
                        field,
                        path,
                    }) => {
                        assert_eq!(index, victim);
                        assert_ne!(stored_crc, computed_crc);
                        assert!(offset as usize <= at, "flip at {at}: offset {offset}");
                        assert!(field == "header_crc" || field == "record_crc");
                        assert_eq!(path, Path::new("mem.f2mrec"));
                    }
                    Err(e) => panic!("flip at {at}: frame {i}: unexpected error {e}"),
                    Ok(_) => panic!("flip at {at}: corrupt frame {i} read as valid"),
                }
            } else {
                let f = res.unwrap_or_else(|e| panic!("flip at {at}: frame {i}: {e}"));
                assert_eq!(f.payload, &payload_for(i)[..], "flip at {at}, frame {i}");
                assert_eq!(f.ground_truth, gt_for(i));
            }
        }
        // The sequential reader skips it and counts it.
        let mut it = r.frames(true);
        let mut seen = 0;
        while let Some(f) = it.next_frame() {
            assert_ne!(f.unwrap().meta.index, victim);
            seen += 1;
        }
        assert_eq!((seen, it.skipped()), (n - 1, 1), "flip at {at}");
        tried += 1;
    }
    tried
}

#[test]
fn flipped_byte_anywhere_in_a_middle_frame_fails_only_that_frame() {
    for finish in [false, true] {
        let p = tmp(&format!("flip-{finish}.f2mrec"));
        let full = make(&p, 6, finish);
        let r = Reader::open(&p).unwrap();
        // Frame 3 (MJPEG, no GT) and frame 4 (YUYV, with GT): every byte of each record.
        for victim in [3u32, 4] {
            let start = r.offsets()[victim as usize] as usize;
            let end = r.offsets()[victim as usize + 1] as usize;
            let tried = flip_and_check(&full, victim, 6, start..end);
            assert_eq!(tried, end - start);
        }
    }
}

#[test]
fn flipped_payload_byte_in_the_first_and_last_frame() {
    let p = tmp("flip-edges.f2mrec");
    let full = make(&p, 4, false);
    let r = Reader::open(&p).unwrap();
    let first = r.offsets()[0] as usize;
    let last = r.offsets()[3] as usize;
    // Frame 0: whole record, header included (resync finds frame 1).
    flip_and_check(&full, 0, 4, first..r.offsets()[1] as usize);
    // Last frame: payload, GT and CRC (a damaged last header reads as a torn tail).
    flip_and_check(&full, 3, 4, last + 52..full.len());
}

#[test]
fn damaged_header_region_is_reported_at_open() {
    let p = tmp("damaged.f2mrec");
    let mut b = make(&p, 5, false);
    let r = open_bytes(&b).unwrap();
    let at = r.offsets()[2] as usize;
    drop(r);
    b[at + 5] ^= 1; // record_len of frame 2
    let mut r = open_bytes(&b).unwrap();
    let d = r.report().damaged.clone();
    assert_eq!(d.len(), 1);
    assert_eq!(
        (d[0].offset, d[0].first_frame, d[0].frames),
        (at as u64, 2, 1)
    );
    let mut buf = Vec::new();
    let e = r.read_frame(2, &mut buf).unwrap_err();
    assert!(
        matches!(
            e,
            FrameError::Corrupt {
                index: 2,
                field: "header_crc",
                ..
            }
        ),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("mem.f2mrec") && msg.contains("frame 2") && msg.contains("header_crc"),
        "{msg}"
    );
}

#[test]
fn append_after_reopen_continues_numbering() {
    // Clean close with index, then append, finish, append again without finishing.
    let p = tmp("append.f2mrec");
    make(&p, 4, true);
    let opts = WriterOptions {
        sync: SyncPolicy::EveryFrames(2),
        write_index: true,
    };
    let (mut w, rep) = Writer::append(&p, opts).unwrap();
    assert_eq!(
        (rep.frames, rep.had_index, rep.truncated_tail),
        (4, true, None)
    );
    assert!(rep.removed_bytes > 0);
    write_frames(&mut w, 4..7);
    w.finish().unwrap();
    let (mut w, rep) = Writer::append(&p, WriterOptions::default()).unwrap();
    assert_eq!(rep.frames, 7);
    write_frames(&mut w, 7..9);
    drop(w); // crash-like: no index
    let mut r = Reader::open(&p).unwrap();
    assert!(!r.report().indexed);
    assert_eq!(r.frame_count(), 9);
    let mut buf = Vec::new();
    for i in 0..9 {
        check_frame(&mut r, i, &mut buf);
    }
    assert_eq!(r.header().meta("producer"), Some("f2m-tests"));
}

#[test]
fn append_cuts_a_torn_tail() {
    let p = tmp("append-torn.f2mrec");
    let full = make(&p, 5, false);
    let r = Reader::open(&p).unwrap();
    let last = r.offsets()[4] as usize;
    drop(r);
    let cut = last + 70; // inside frame 4's payload
    std::fs::write(&p, &full[..cut]).unwrap();
    let (mut w, rep) = Writer::append(&p, WriterOptions::default()).unwrap();
    assert_eq!(rep.frames, 4);
    assert_eq!(rep.truncated_tail.map(|t| t.offset), Some(last as u64));
    assert_eq!(rep.removed_bytes, 70);
    write_frames(&mut w, 4..6);
    w.finish().unwrap();
    let mut r = Reader::open(&p).unwrap();
    assert!(r.report().indexed);
    assert_eq!(r.frame_count(), 6);
    let mut buf = Vec::new();
    for i in 0..6 {
        check_frame(&mut r, i, &mut buf);
    }
    // The file equals one written in one go.
    let p2 = tmp("append-torn-ref.f2mrec");
    assert_eq!(std::fs::read(&p).unwrap(), make(&p2, 6, true));
}

#[test]
fn bad_file_headers_are_errors_that_name_the_field() {
    let p = tmp("hdr.f2mrec");
    let good = make(&p, 2, true);
    let err = |b: &[u8]| {
        open_bytes(b)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };

    let mut b = good.clone();
    b[1] = b'X';
    let e = err(&b);
    assert!(
        e.contains("mem.f2mrec") && e.contains("`magic`") && e.contains("F2MREC"),
        "{e}"
    );

    let mut b = good.clone();
    b[8] = 2;
    let e = err(&b);
    assert!(e.contains("`version`: expected 1, found 2"), "{e}");

    let mut b = good.clone();
    b[30] ^= 0x20; // inside the calibration text
    assert!(
        matches!(open_bytes(&b), Err(OpenError::HeaderCrc { .. })),
        "{}",
        err(&b)
    );

    let mut b = good.clone();
    b[12] ^= 1; // header_len
    assert!(err(&b).contains("`header_len`"), "{}", err(&b));

    assert!(err(b"not a recording at all").contains("`magic`"));
    assert!(matches!(
        Reader::open(tmp("does-not-exist.f2mrec")),
        Err(OpenError::Io { .. })
    ));
}

#[test]
fn writer_rejects_inconsistent_frames() {
    let p = tmp("reject.f2mrec");
    let mut w = Writer::create(&p, &header(), WriterOptions::default()).unwrap();
    let l = FrameLayout {
        pixel_format: PixelFormat::Yuyv,
        width_px: 4,
        height_px: 2,
        stride_bytes: 8,
    };
    let e = w
        .write_frame(&NewFrame {
            v4l2_sequence: 0,
            ts_capture_ns: 0,
            layout: l,
            payload: &[0; 15],
            ground_truth: None,
        })
        .unwrap_err();
    assert!(e.to_string().contains("at least 16"), "{e}");
    assert_eq!(w.frame_count(), 0);
    write_frames(&mut w, 0..1);
    w.finish().unwrap();
    assert_eq!(Reader::open(&p).unwrap().frame_count(), 1);
}

use f2m_tests::Rng;

/// Everything a caller can do with an opened reader; must never panic.
fn exercise(b: &[u8]) -> u32 {
    let Ok(mut r) = open_bytes(b) else { return 0 };
    let mut buf = Vec::new();
    let mut ok = 0;
    for i in 0..r.frame_count().min(64) {
        if let Ok(f) = r.read_frame(i, &mut buf) {
            assert!(f.payload.len() == f.meta.payload_len as usize);
            ok += 1;
        }
        let _ = r.read_meta(i);
    }
    let mut it = r.frames(true);
    while let Some(f) = it.next_frame() {
        let _ = f.map(|f| f.payload.len());
    }
    ok
}

#[test]
fn mutated_recordings_never_panic() {
    let p = tmp("mut.f2mrec");
    let seeds = [make(&p, 6, true), make(&p, 5, false)];
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut frames_read = 0u64;
    for round in 0..3000 {
        let mut b = seeds[round % 2].clone();
        for _ in 0..1 + rng.below(4) {
            match rng.below(6) {
                0 | 1 => {
                    let at = rng.below(b.len());
                    b[at] = rng.next() as u8;
                }
                2 => {
                    let at = rng.below(b.len());
                    b.truncate(at);
                }
                3 => {
                    // Overwrite a u32 with an extreme value (lengths, counts, offsets).
                    let at = rng.below(b.len().saturating_sub(4));
                    let v = [0u32, 1, 55, 56, u32::MAX, 0x8000_0000][rng.below(6)];
                    if b.len() >= at + 4 {
                        b[at..at + 4].copy_from_slice(&v.to_le_bytes());
                    }
                }
                4 => {
                    // Duplicate a slice (records appearing twice).
                    let a = rng.below(b.len());
                    let l = rng.below(200).min(b.len() - a);
                    let s = b[a..a + l].to_vec();
                    let at = rng.below(b.len());
                    b.splice(at..at, s);
                }
                _ => {
                    let at = rng.below(b.len());
                    b.drain(at..(at + rng.below(64)).min(b.len()));
                }
            }
            if b.is_empty() {
                break;
            }
        }
        frames_read += u64::from(exercise(&b));
    }
    assert!(
        frames_read > 1000,
        "mutations left too few readable frames: {frames_read}"
    );
}

/// The committed fixture (read by the Python reader's check and used as the fuzz seed)
/// is exactly what this writer produces. `F2M_BLESS=1` rewrites it.
#[test]
fn fixture_matches_the_writer() {
    let root = f2m_tests::workspace_root();
    let fixture = root.join("tests/fixtures/recording/tiny.f2mrec");
    let seed = root.join("fuzz/corpus/recording_reader/seed-tiny.f2mrec");
    let p = tmp("fixture.f2mrec");
    let bytes = make(&p, 5, true);
    if std::env::var_os("F2M_BLESS").is_some() {
        for f in [&fixture, &seed] {
            std::fs::create_dir_all(f.parent().unwrap()).unwrap();
            std::fs::write(f, &bytes).unwrap();
        }
    }
    let stored = std::fs::read(&fixture).unwrap();
    assert!(stored == bytes, "{} differs from the writer's output; rerun with F2M_BLESS=1 if the format changed on purpose", fixture.display());
    if let Ok(s) = std::fs::read(&seed) {
        assert_eq!(s, bytes, "{} is stale", seed.display());
    }
    assert!(bytes.len() < 8 << 10);
}

/// The Python reader (`models/fish2mesh/f2mrec.py`) agrees with this writer on the
/// fixture. Runs when a Python with numpy is found (`F2M_PYTHON`, the project-local `.venv`, `python3`).
#[test]
fn python_reader_reads_the_fixture() {
    let root = f2m_tests::workspace_root();
    let script = root.join("tests/peers/recording/check_f2mrec.py");
    let candidates: Vec<String> = std::env::var("F2M_PYTHON")
        .into_iter()
        .chain([
            root.join(".venv/bin/python").to_string_lossy().into_owned(),
            "python3".to_owned(),
        ])
        .collect();
    for py in candidates {
        let has_numpy = std::process::Command::new(&py)
            .args(["-c", "import numpy"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if !has_numpy {
            continue;
        }
        let out = std::process::Command::new(&py)
            .arg(&script)
            .current_dir(&root)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{py} {}: {}\n{}",
            script.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        return;
    }
    eprintln!("python_reader_reads_the_fixture: no Python with numpy found; skipped");
}

#[test]
fn recording_source_counts_gaps_and_the_recorded_rate() {
    use f2m_runtime::capture::{FrameSource, RecordingSource, SourceEvent};
    // The fixture: sequence 10 + 2i (one frame lost before each), 33.33 ms apart.
    let p = tmp("source-rate.f2mrec");
    make(&p, 11, true);
    for looping in [false, true] {
        let mut src = RecordingSource::open(p.clone(), false, looping).unwrap();
        let mut seqs = Vec::new();
        for _ in 0..22 {
            match src.next_frame(&mut |f| seqs.push((f.seq, f.gap))) {
                SourceEvent::Frame => {}
                SourceEvent::End => break,
                ev => panic!("looping {looping}: {ev:?}"),
            }
        }
        let passes = if looping { 2 } else { 1 };
        assert_eq!(seqs.len(), 11 * passes);
        let st = src.stats();
        assert_eq!(st.frames, 11 * passes as u64);
        // No gap across the loop's wrap: a new pass is a new stream.
        assert_eq!(st.gaps, 10 * passes as u64, "{seqs:?}");
        assert_eq!(st.corrupt, 0);
        assert_eq!(st.seq_steps, 20 * passes as u64);
        assert_eq!(st.stream_ns, 10 * passes as u64 * 33_333_333);
        assert_eq!(st.intervals, 10 * passes as u64);
        // The rate the daemon's summary prints: 60 sequence steps per second (30 frames
        // recorded, one lost between each).
        let driver_fps = st.seq_steps as f64 / (st.stream_ns as f64 * 1e-9);
        assert!((driver_fps - 60.0).abs() < 1e-3, "{driver_fps}");
        let fps = st.intervals as f64 / (st.stream_ns as f64 * 1e-9);
        assert!((fps - 30.0).abs() < 1e-3, "{fps}");
    }
}

#[test]
fn a_frame_declaring_a_huge_size_is_refused_before_anything_is_sized_from_it() {
    // An MJPEG frame's declared height sizes the RGB8 buffer of `f2m recording export`
    // and replay: 64 x 200000 would be 38 MB, 4096 x 2^20 12 GB. Refused by field.
    let p = tmp("huge.f2mrec");
    let mut w = Writer::create(&p, &header(), WriterOptions::default()).unwrap();
    let l = FrameLayout { pixel_format: PixelFormat::Mjpeg, width_px: 64, height_px: 200_000, stride_bytes: 0 };
    match w.write_frame(&NewFrame { v4l2_sequence: 0, ts_capture_ns: 0, layout: l, payload: &[0xff, 0xd8, 0xff, 0xd9], ground_truth: None }) {
        Ok(_) => {
            w.finish().unwrap();
            let mut r = Reader::open(&p).unwrap();
            let mut buf = Vec::new();
            let e = r.read_frame(0, &mut buf).unwrap_err();
            let text = e.to_string();
            assert!(text.contains("height_px") && text.contains("1..=4096"), "{text}");
            assert!(e.is_corrupt_frame(), "skippable like any corrupt frame: {text}");
        }
        // A writer that refuses it up front is as good.
        Err(e) => assert!(e.to_string().contains("height"), "{e}"),
    }
}
