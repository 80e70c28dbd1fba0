//! `f2m profile v4l:/dev/videoN`: the daemon's capture thread and latest-frame handoff,
//! at the camera's pace.

use super::*;

/// Live: a capture thread feeds the latest-frame-wins handoff, the pipelines take from it.
pub(super) fn run_live(a: &Args, device: PathBuf) -> Result<()> {
    let calib = f2m_runtime::lens::file::load(&a.calib).with_context(|| format!("loading {}", a.calib.display()))?;
    let pixel_format = PixelFormat::from_name(&a.format)
        .with_context(|| format!("--format `{}`: expected yuyv, grey, mjpeg or rgb24", a.format))?;
    if a.fps == 0 {
        bail!("--fps 0: expected a frame rate > 0");
    }
    let request = CameraRequest {
        pixel_format,
        width_px: calib.width_px,
        height_px: calib.height_px,
        fps: a.fps,
        buffers: 4,
        timeout: std::time::Duration::from_secs(1),
    };
    let mut source = V4lSource::open(device.clone(), request)?;
    let layout = source.layout();
    let fps = if source.fps() > 0.0 { source.fps() } else { f64::from(a.fps) };
    let period_us = (1e6 / fps).round() as u64;
    let n = a.frames.unwrap_or(100) as usize;
    if n == 0 {
        bail!("--frames 0: nothing to measure");
    }
    let mut runs = build_runs(a, &calib, &a.calib.display().to_string(), layout, n)?;
    println!("{}: {}; measuring {n} frames after {} warm-up", device.display(), source.describe(), a.warmup);

    let (producer, mut consumer) = handoff::channel(handoff::capacity_for(&layout));
    let capture = std::thread::Builder::new()
        .name("capture".into())
        .spawn(move || {
            let mut lost = None;
            loop {
                let mut closed = false;
                let ev = source.next_frame(&mut |f| {
                    let info = FrameInfo { seq: f.seq, ts_capture_ns: f.ts_capture_ns, source_gap: f.gap };
                    if let Err(handoff::PublishError::Closed) = producer.publish(info, f.bytes) {
                        closed = true;
                    }
                });
                match ev {
                    _ if closed => break,
                    SourceEvent::Frame | SourceEvent::Dropped => {}
                    SourceEvent::End => break,
                    SourceEvent::Lost(why) => {
                        lost = Some(why);
                        break;
                    }
                }
            }
            producer.close();
            (source.stats(), lost)
        })
        .context("starting the capture thread")?;

    let mut t_measure = None;
    let mut stale_at_start = 0u64;
    let total = a.warmup as usize + n;
    let mut k = 0usize;
    let mut timed_out = false;
    while k < total {
        if k == a.warmup as usize {
            stale_at_start = consumer.stats().stale_dropped;
        }
        let taken = match consumer.take(std::time::Duration::from_secs(3)) {
            Ok(Some(t)) => t,
            Ok(None) => {
                timed_out = true;
                break;
            }
            Err(handoff::Closed) => break,
        };
        let record = k >= a.warmup as usize;
        if record && t_measure.is_none() {
            t_measure = Some(Instant::now());
        }
        let info = taken.info;
        let count = runs.len();
        for j in 0..count {
            let idx = if k % 2 == 0 { j } else { count - 1 - j };
            if let Some(r) = runs.get_mut(idx) {
                r.step(&layout, taken.bytes, info.seq, info.ts_capture_ns, record, true)?;
            }
        }
        k += 1;
    }
    let wall_s = t_measure.map_or(0.0, |t| t.elapsed().as_secs_f64());
    let stale = consumer.stats().stale_dropped.saturating_sub(stale_at_start);
    consumer.close();
    let (stats, lost) = capture.join().map_err(|_| anyhow::anyhow!("the capture thread panicked"))?;
    if let Some(why) = &lost {
        eprintln!("{}: camera lost after {k} frames: {why}; reporting what was measured", device.display());
    }
    if timed_out {
        eprintln!("{}: no frame for 3 s after {k} frames; reporting what was measured", device.display());
    }
    println!(
        "{}: {} frames captured at {fps:.2} fps (driver), {} lost by the driver, {} corrupt buffers (whole run, warm-up included)",
        device.display(),
        stats.frames,
        stats.gaps,
        stats.corrupt
    );
    let drops = LiveDrops { stale: stale as u32, gaps: stats.gaps as u32 };
    finish(a, &runs, wall_s, period_us, stats.corrupt as u32, Some(drops), &device.display().to_string())
}
