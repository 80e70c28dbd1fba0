//! `f2m receive`: listen to the joints link (UDP) or decode a capture of the serial link
//! (a file of COBS frames), and report what arrived: rate, gaps, corrupt packets,
//! duplicates, reordering and latency, periodically on stderr and as a summary on stdout.
//! Poses go to `--out` as JSON lines; heartbeats and status packets are logged to stderr.
//!
//! SIGINT or SIGTERM ends listening like `--timeout` does: the summary is printed and
//! every pose already received is in `--out`.
//!
//! Exit status: 0 after `--count` packets or `--poses` poses, on `--timeout`, on a signal, or at the end of the file,
//! when at least one packet arrived; 1 (with a message naming the source) when none did.

use std::fmt::Display;
use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::ArgGroup;
use f2m_runtime::clock::monotonic_now_ns;
use f2m_runtime::link::secure::keyfile;
use f2m_runtime::link::{
    Accepted, Arrival, DropCounts, FrameDecoder, LinkStats, Message, Opener, LinkPose, TrackingState,
    UdpReceiver, UdpRecvError,
};
use hdrhistogram::Histogram;
use serde::Serialize;

#[derive(clap::Args)]
#[command(group(ArgGroup::new("source").required(true).args(["udp", "serial_file"])))]
pub struct Args {
    /// Listen for link datagrams on ADDR:PORT (port 0 picks a free port; the address
    /// listened on is printed to stderr first).
    #[arg(long, value_name = "ADDR:PORT")]
    udp: Option<String>,
    /// Decode a file of COBS frames (what the serial link, e.g. a qemu serial port, wrote).
    #[arg(long, value_name = "PATH")]
    serial_file: Option<PathBuf>,
    /// Write each pose as one JSON line to FILE (duplicates are not written).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Stop after N packets of any kind (duplicates not counted).
    #[arg(long, value_name = "N")]
    count: Option<u64>,
    /// Stop after N poses (heartbeats and status packets not counted).
    #[arg(long, value_name = "N")]
    poses: Option<u64>,
    /// Stop after S seconds of listening (UDP).
    #[arg(long, value_name = "S")]
    timeout: Option<f64>,
    /// Seconds between progress lines on stderr (0: none).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    every: f64,
    /// Accept only packets sealed with this pre-shared link key (`f2m keygen`; the file
    /// must be owner-only, mode 0600). Plaintext, forged, replayed and stale-boot packets
    /// are dropped and counted by reason. Without it the receiver takes plaintext and
    /// warns: anyone on the network can forge poses.
    #[arg(long, value_name = "FILE")]
    key: Option<PathBuf>,
}

/// One line of `--out`.
#[derive(Serialize)]
struct PoseLine<'a> {
    seq: u32,
    ts_capture_ns: u64,
    ts_emit_ns: u64,
    /// `null` when the sender has no estimate (`CONFIDENCE_UNKNOWN` on the wire).
    confidence: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    in_view_mask: Option<u32>,
    joints_in_head_m: &'a [[f32; 3]; 24],
    #[serde(skip_serializing_if = "Option::is_none")]
    rotations: Option<&'a [[f32; 4]; 24]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    betas: Option<&'a [f32; 10]>,
}

/// Corrupt packets logged one by one before only the counter goes on.
const CORRUPT_LOGGED: u64 = 10;

/// What is reported, whatever the source.
struct Report {
    source: String,
    out: Option<(PathBuf, BufWriter<File>)>,
    /// End-to-end latency (receiver now - capture), microseconds.
    e2e_us: Histogram<u64>,
    /// Sender pipeline latency (emit - capture), microseconds.
    pipeline_us: Histogram<u64>,
    poses: u64,
    heartbeats: u64,
    statuses: u64,
    corrupt_logged: u64,
    rejected_logged: u64,
    started: Instant,
    last_progress: (Instant, u64),
}

fn histogram() -> Result<Histogram<u64>> {
    // 1 us .. 1 h, 3 significant digits.
    Histogram::new_with_bounds(1, 3_600_000_000, 3).context("creating a latency histogram")
}

fn ms(us: u64) -> f64 {
    us as f64 / 1000.0
}

fn quantiles(h: &Histogram<u64>) -> String {
    if h.is_empty() {
        return "no samples".to_owned();
    }
    format!(
        "p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} samples)",
        ms(h.value_at_quantile(0.5)),
        ms(h.value_at_quantile(0.99)),
        ms(h.max()),
        h.len()
    )
}

impl Report {
    fn new(source: String, out: Option<&PathBuf>) -> Result<Report> {
        let out = match out {
            Some(path) => {
                let file =
                    File::create(path).with_context(|| format!("creating {}", path.display()))?;
                Some((path.clone(), BufWriter::new(file)))
            }
            None => None,
        };
        let now = Instant::now();
        Ok(Report {
            source,
            out,
            e2e_us: histogram()?,
            pipeline_us: histogram()?,
            poses: 0,
            heartbeats: 0,
            statuses: 0,
            corrupt_logged: 0,
            rejected_logged: 0,
            started: now,
            last_progress: (now, 0),
        })
    }

    fn on_accepted(&mut self, accepted: &Accepted) -> Result<()> {
        if accepted.arrival == Arrival::Duplicate {
            return Ok(());
        }
        let repr = &accepted.repr;
        match &repr.message {
            Message::Pose(pose) => {
                self.poses += 1;
                if let Some(latency_ns) = accepted.latency_ns {
                    self.e2e_us.saturating_record((latency_ns / 1000).max(1));
                }
                let pipeline_ns = repr.ts_emit_ns.saturating_sub(pose.ts_capture_ns);
                self.pipeline_us
                    .saturating_record((pipeline_ns / 1000).max(1));
                self.write_pose(repr.sequence, repr.ts_emit_ns, pose)?;
            }
            Message::Heartbeat(hb) => {
                self.heartbeats += 1;
                eprintln!(
                    "heartbeat seq {}: uptime {:.1} s, frames captured {}, dropped {}",
                    repr.sequence,
                    hb.uptime_ns as f64 * 1e-9,
                    hb.frames_captured,
                    hb.frames_dropped
                );
            }
            Message::Status(st) => {
                self.statuses += 1;
                let state = match st.state {
                    TrackingState::Tracking => "tracking",
                    TrackingState::NoCamera => "no camera",
                    TrackingState::Error => "error",
                };
                eprintln!(
                    "status seq {}: {state} (code {}), frames captured {}, dropped stale {}, dropped corrupt {}, camera reopens {}",
                    repr.sequence, st.code, st.frames_captured, st.dropped_stale, st.dropped_corrupt, st.camera_reopens
                );
            }
        }
        Ok(())
    }

    fn write_pose(&mut self, seq: u32, ts_emit_ns: u64, pose: &LinkPose) -> Result<()> {
        let Some((path, out)) = &mut self.out else {
            return Ok(());
        };
        let line = PoseLine {
            seq,
            ts_capture_ns: pose.ts_capture_ns,
            ts_emit_ns,
            confidence: (pose.confidence != f2m_runtime::link::CONFIDENCE_UNKNOWN).then_some(pose.confidence),
            in_view_mask: pose.in_view_mask,
            joints_in_head_m: &pose.joints_in_head_m,
            rotations: pose.rotations.as_ref(),
            betas: pose.betas.as_ref(),
        };
        serde_json::to_writer(&mut *out, &line)
            .with_context(|| format!("writing {}", path.display()))?;
        out.write_all(b"\n")
            .with_context(|| format!("writing {}", path.display()))
    }

    fn on_rejected(&mut self, what: impl Display) {
        self.rejected_logged += 1;
        if self.rejected_logged <= CORRUPT_LOGGED {
            eprintln!("dropped: {what}");
        }
        if self.rejected_logged == CORRUPT_LOGGED {
            eprintln!("dropped: further refused packets are only counted (summary: by reason)");
        }
    }

    fn on_corrupt(&mut self, what: impl Display) {
        self.corrupt_logged += 1;
        if self.corrupt_logged <= CORRUPT_LOGGED {
            eprintln!("corrupt: {what}");
        }
        if self.corrupt_logged == CORRUPT_LOGGED {
            eprintln!("corrupt: further corrupt packets are only counted");
        }
    }

    fn flush(&mut self) -> Result<()> {
        if let Some((path, out)) = &mut self.out {
            out.flush()
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(())
    }

    fn progress(&mut self, stats: &LinkStats) -> Result<()> {
        let (since, received_then) = self.last_progress;
        let dt = since.elapsed().as_secs_f64();
        let rate = (stats.received - received_then) as f64 / dt.max(1e-9);
        eprintln!(
            "{:.1} packets/s, received {}, gaps {}, corrupt {}, duplicates {}, reordered {}, e2e latency {}",
            rate,
            stats.received,
            stats.gaps,
            stats.corrupt,
            stats.duplicates,
            stats.reordered,
            quantiles(&self.e2e_us)
        );
        self.last_progress = (Instant::now(), stats.received);
        self.flush()
    }

    fn summary(&mut self, stats: &LinkStats, end_to_end: bool) -> Result<()> {
        self.flush()?;
        let secs = self.started.elapsed().as_secs_f64();
        println!(
            "received {} packets ({} poses, {} heartbeats, {} status) from {} in {:.2} s: {:.1} packets/s",
            stats.received,
            self.poses,
            self.heartbeats,
            self.statuses,
            self.source,
            secs,
            stats.received as f64 / secs.max(1e-9)
        );
        println!(
            "gaps {}, corrupt {}, duplicates {}, reordered {}, unknown kind {}, sender restarts {}",
            stats.gaps,
            stats.corrupt,
            stats.duplicates,
            stats.reordered,
            stats.unknown_kind,
            stats.restarts
        );
        if end_to_end {
            println!(
                "end-to-end latency (now - ts_capture_ns, CLOCK_MONOTONIC): {}",
                quantiles(&self.e2e_us)
            );
            if stats.latency.clock_mismatch > 0 {
                println!(
                    "warning: {} poses were captured after they arrived: sender and receiver do not share CLOCK_MONOTONIC (different hosts?), end-to-end latency is meaningless",
                    stats.latency.clock_mismatch
                );
            }
        }
        println!(
            "sender pipeline latency (ts_emit_ns - ts_capture_ns): {}",
            quantiles(&self.pipeline_us)
        );
        if let Some((path, _)) = &self.out {
            println!("wrote {} poses to {}", self.poses, path.display());
        }
        Ok(())
    }
}

/// The secure envelope's summary line.
fn print_secure(c: &DropCounts) {
    println!(
        "sealed: accepted {}, sender boots {}; dropped {}: plaintext {}, malformed {}, unknown key {}, forged {}, replayed {}, too old {}, retired boot {}, stale boot {}",
        c.accepted,
        c.boots,
        c.dropped(),
        c.plaintext,
        c.malformed,
        c.unknown_key,
        c.forged,
        c.replayed,
        c.too_old,
        c.retired_boot,
        c.stale_boot
    );
}

/// Set by SIGINT / SIGTERM: stop listening, report, flush.
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, std::sync::atomic::Ordering::SeqCst);
}

fn stop_requested() -> bool {
    STOP.load(std::sync::atomic::Ordering::SeqCst)
}

pub fn run(a: Args) -> Result<()> {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
    }
    if Duration::try_from_secs_f64(a.every).is_err() {
        bail!("--every is {}, expected a number of seconds >= 0", a.every);
    }
    if let Some(t) = a.timeout {
        if t <= 0.0 || Duration::try_from_secs_f64(t).is_err() {
            bail!("--timeout is {t}, expected a number of seconds > 0");
        }
    }
    match (&a.udp, &a.serial_file) {
        (Some(addr), _) => run_udp(addr, &a),
        (None, Some(path)) => run_file(path, &a),
        (None, None) => bail!("give --udp ADDR:PORT or --serial-file PATH"),
    }
}

fn run_udp(addr: &str, a: &Args) -> Result<()> {
    let mut rx = UdpReceiver::bind(addr)?;
    let local = rx.local_addr();
    match &a.key {
        Some(path) => {
            let key = keyfile::load(path)?;
            rx = rx.with_opener(Opener::new(&key));
            eprintln!("listening on udp {local} (sealed, key id {})", key.id);
        }
        None => eprintln!(
            "listening on udp {local}\nwarning: PLAINTEXT link: anyone who can reach this port can forge poses (pass --key)"
        ),
    }
    let mut report = Report::new(format!("udp {local}"), a.out.as_ref())?;
    let deadline = a
        .timeout
        .map(|s| report.started + Duration::from_secs_f64(s));
    let every = (a.every > 0.0).then(|| Duration::from_secs_f64(a.every));
    let mut next_progress = every.map(|e| report.started + e);
    loop {
        if a.count.is_some_and(|n| rx.stats().received >= n) || a.poses.is_some_and(|n| report.poses >= n) || stop_requested() {
            break;
        }
        let now = Instant::now();
        if deadline.is_some_and(|d| now >= d) {
            break;
        }
        if let Some(due) = next_progress.filter(|&due| now >= due) {
            report.progress(rx.stats())?;
            next_progress = every.map(|e| due + e);
        }
        // Wake for the deadline and the next progress line, and at least every 100 ms.
        let wait = [deadline, next_progress]
            .into_iter()
            .flatten()
            .map(|t| t.saturating_duration_since(now))
            .fold(Duration::from_millis(100), Duration::min);
        match rx.recv(Some(wait)) {
            Ok(Some(accepted)) => report.on_accepted(&accepted)?,
            Ok(None) => {}
            Err(e @ UdpRecvError::Decode { .. }) => report.on_corrupt(e),
            Err(e @ UdpRecvError::Rejected { .. }) => report.on_rejected(e),
            // A signal interrupts the wait (EINTR): stop as asked.
            Err(_) if stop_requested() => break,
            Err(e) => return Err(e.into()),
        }
    }
    let stats = rx.stats().clone();
    report.summary(&stats, true)?;
    if let Some(c) = rx.secure_counts() {
        print_secure(c);
    }
    if stats.received == 0 {
        let within = a
            .timeout
            .map_or_else(String::new, |t| format!(" within {t} s"));
        bail!("no packets arrived on udp {local}{within} ({} corrupt datagrams): is the sender pointed at this address?", stats.corrupt);
    }
    Ok(())
}

fn run_file(path: &PathBuf, a: &Args) -> Result<()> {
    let mut file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut report = Report::new(format!("serial file {}", path.display()), a.out.as_ref())?;
    let mut stats = LinkStats::new();
    let mut decoder = FrameDecoder::new();
    let mut opener = match &a.key {
        Some(key) => Some(Opener::new(&keyfile::load(key)?)),
        None => {
            eprintln!("warning: PLAINTEXT link capture: frames are not authenticated (pass --key)");
            None
        }
    };
    let mut opened = [0u8; f2m_runtime::link::MAX_PACKET_LEN];
    let mut chunk = vec![0u8; 64 * 1024];
    let mut read_total = 0u64;
    'read: loop {
        let n = file
            .read(&mut chunk)
            .with_context(|| format!("reading {}", path.display()))?;
        if n == 0 {
            break;
        }
        let read_before = read_total;
        read_total += n as u64;
        let mut input = &chunk[..n];
        while let Some(frame) = decoder.next_frame(&mut input) {
            // Offset in the file of this frame's delimiter.
            let offset = (read_before + (n - input.len()) as u64).saturating_sub(1);
            let now_ns = monotonic_now_ns();
            let frame = match (frame, &mut opener) {
                (Ok(bytes), Some(o)) => match o.open(bytes, &mut opened, now_ns) {
                    Ok(p) => {
                        if p.new_boot {
                            stats.new_session();
                        }
                        Ok(p.packet)
                    }
                    Err(e) => {
                        report.on_rejected(format_args!("{}: frame ending at byte {offset}: {e}", path.display()));
                        continue;
                    }
                },
                (f, _) => f,
            };
            match frame {
                Ok(bytes) => match stats.ingest(bytes, now_ns) {
                    Ok(accepted) => report.on_accepted(&accepted)?,
                    Err(e) => report.on_corrupt(format_args!(
                        "{}: frame ending at byte {offset}: {e}",
                        path.display()
                    )),
                },
                Err(e) => {
                    stats.record_corrupt();
                    report.on_corrupt(format_args!(
                        "{}: frame ending at byte {offset}: {e}",
                        path.display()
                    ));
                }
            }
            if a.count.is_some_and(|c| stats.received >= c) || a.poses.is_some_and(|n| report.poses >= n) {
                break 'read;
            }
        }
    }
    if decoder.pending_len() > 0 && a.count.is_none_or(|c| stats.received < c) {
        eprintln!(
            "{}: {} bytes at the end without a 0x00 delimiter (a cut frame), ignored",
            path.display(),
            decoder.pending_len()
        );
    }
    // A capture replayed from a file: its timestamps are from another time (and often
    // another host's clock), so only the sender-side latency is reported.
    report.summary(&stats, false)?;
    if let Some(o) = &opener {
        print_secure(o.counts());
    }
    if stats.received == 0 {
        bail!(
            "no valid packet in {} ({} bytes, {} corrupt frames), expected COBS frames ending in 0x00 (PROTOCOL.md)",
            path.display(),
            decoder.stats().bytes,
            stats.corrupt
        );
    }
    Ok(())
}
