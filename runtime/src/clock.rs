//! The protocol's timestamp clock (`PROTOCOL.md`, "Clocks"): `CLOCK_MONOTONIC` in
//! nanoseconds, the clock V4L2 stamps capture buffers with. It never jumps (NTP slews
//! and steps `CLOCK_REALTIME`, not this), so intervals on one host are exact; it counts
//! from boot, so values from two hosts cannot be compared.
//!
//! A leaf (`std`): the link stamps packets with it, capture stamps frames with it.
//! `link::clock` re-exports it.

/// Now on `CLOCK_MONOTONIC`, nanoseconds.
#[cfg(unix)]
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC exists on every unix
    // this builds for, so the call cannot fail (it would leave `ts` at zero).
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// Elsewhere: a process-local monotonic clock (timestamps from two processes are not
/// comparable there; end-to-end latency needs unix).
#[cfg(not(unix))]
pub fn monotonic_now_ns() -> u64 {
    use std::sync::OnceLock;
    use std::time::Instant;
    static START: OnceLock<Instant> = OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_nanos() as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn monotonic_nanoseconds_nested_in_an_instant_interval() {
        let outer = std::time::Instant::now();
        let t0 = super::monotonic_now_ns();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let t1 = super::monotonic_now_ns();
        let outer_ns = outer.elapsed().as_nanos() as u64;
        // Nanoseconds, advancing; on Linux std's Instant reads the same clock, so the inner
        // interval cannot be longer than the outer one (whatever the scheduler does).
        assert!(t0 > 0 && t1 - t0 >= 20_000_000, "{t0} {t1}");
        #[cfg(target_os = "linux")]
        assert!(t1 - t0 <= outer_ns, "{} > {}", t1 - t0, outer_ns);
    }
}
