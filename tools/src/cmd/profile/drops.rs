//! The latest-frame scheduler's drops, replayed: what the daemon would have dropped
//! had the frames arrived at the recorded period with the measured times.

/// Frames a latest-frame scheduler drops when frame `i` arrives at `i * period` and the
/// frame it takes needs `service_us[i]`.
pub fn simulate_stale_drops(service_us: &[f64], period_us: f64) -> u32 {
    let n = service_us.len();
    let (mut free_at, mut next, mut dropped) = (0.0f64, 0usize, 0u32);
    while next < n {
        let start = free_at.max(next as f64 * period_us);
        let arrived = if period_us > 0.0 { (start / period_us).floor() as usize } else { n - 1 };
        let latest = arrived.clamp(next, n - 1);
        dropped += (latest - next) as u32;
        free_at = start + service_us.get(latest).copied().unwrap_or(0.0);
        next = latest + 1;
    }
    dropped
}

#[cfg(test)]
mod tests {
    use super::simulate_stale_drops;

    #[test]
    fn stale_drops_follow_the_latest_frame_schedule() {
        // Fast enough: nothing dropped.
        assert_eq!(simulate_stale_drops(&[10.0; 8], 33.0), 0);
        // Frame 0 takes 2.5 periods: frames 1 and 2 arrive meanwhile, 1 is superseded by 2.
        assert_eq!(simulate_stale_drops(&[82.5, 10.0, 10.0, 10.0], 33.0), 1);
        // Every frame takes 3.5 periods: starts at frames 0, 3, 6, 8; 1, 2, 4, 5, 7 go.
        assert_eq!(simulate_stale_drops(&[115.0; 9], 33.0), 5);
    }
}
