//! The numbers of one run: its summary (percentiles, fps, jitter, drops), the printed
//! table and the JSON.

use super::*;

pub(super) struct Summary {
    pub(super) stages: Vec<[u64; 6]>,
    pub(super) fps: f64,
    pub(super) dropped_stale: u32,
    /// Frames the camera driver lost (live only).
    pub(super) gaps: u32,
    pub(super) jitter_us: f64,
    pub(super) frames: usize,
}

pub(super) fn summarise(r: &Run, wall_s: f64, period_us: f64) -> Summary {
    let stages = r
        .hist
        .iter()
        .map(|h| {
            if h.is_empty() {
                [0; 6]
            } else {
                [h.min(), h.value_at_quantile(0.5), h.value_at_quantile(0.9), h.value_at_quantile(0.99), h.value_at_quantile(0.999), h.max()]
            }
        })
        .collect();
    let e2e: Vec<f64> = r.per_frame_us.iter().map(|v| f64::from(v[E2E])).collect();
    let n = e2e.len();
    let mean = e2e.iter().sum::<f64>() / n.max(1) as f64;
    let var = e2e.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n.max(1) as f64;
    let fps = if wall_s > 0.0 { n as f64 / wall_s } else { 0.0 };
    Summary { stages, fps, dropped_stale: simulate_stale_drops(&e2e, period_us), gaps: 0, jitter_us: var.sqrt(), frames: n }
}

pub(super) fn print_table(label: &str, s: &Summary, corrupt: u32, failed: u32, live: bool) {
    println!("{label}");
    println!("  {:<13} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}", "stage (us)", "min", "p50", "p90", "p99", "p99.9", "max");
    for (name, v) in STAGES.iter().zip(&s.stages) {
        println!("  {:<13} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}", name, v[0], v[1], v[2], v[3], v[4], v[5]);
    }
    println!(
        "  {} frames, {:.1} fps sustained, jitter {:.0} us, dropped {} ({} stale{}, {} corrupt, {} failed{})",
        s.frames,
        s.fps,
        s.jitter_us,
        s.dropped_stale + s.gaps + corrupt + failed,
        s.dropped_stale,
        if live { "" } else { " at the recorded rate" },
        corrupt,
        failed,
        if live { format!(", {} lost by the driver", s.gaps) } else { String::new() }
    );
}

pub(super) fn summary_json(s: &Summary, corrupt: u32, failed: u32, period_us: u64) -> Value {
    let mut stages = serde_json::Map::new();
    for (name, v) in STAGES.iter().zip(&s.stages) {
        stages.insert(
            name.to_string(),
            json!({"min_us": v[0], "p50_us": v[1], "p90_us": v[2], "p99_us": v[3], "p999_us": v[4], "max_us": v[5]}),
        );
    }
    json!({
        "stages": stages,
        "fps": s.fps,
        "dropped": s.dropped_stale + s.gaps + corrupt + failed,
        "dropped_stale": s.dropped_stale,
        "driver_gaps": s.gaps,
        "corrupt": corrupt,
        "failed": failed,
        "jitter_us": s.jitter_us,
        "frames": s.frames,
        "frame_period_us": period_us,
    })
}
