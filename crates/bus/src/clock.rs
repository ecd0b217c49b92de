//! The clocks of the bus: CLOCK_MONOTONIC for `mono_send_ns` and latencies (the same clock in every process on
//! the machine, unlike `std::time::Instant`, whose origin is private to a process), and a random `run_id`.

use std::hash::{BuildHasher, Hasher};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

/// CLOCK_MONOTONIC now (ns): comparable between processes on one machine.
pub fn mono_now_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    (t.tv_sec as u64).wrapping_mul(1_000_000_000).wrapping_add(t.tv_nsec as u64)
}

/// A random, non-zero run id: the wall clock, the process id, the monotonic clock, a per-process counter and
/// the standard library's random hasher keys, mixed.
pub fn new_run_id() -> u64 {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let wall = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    for v in [wall, u64::from(std::process::id()), mono_now_ns(), COUNTER.fetch_add(1, Ordering::Relaxed)] {
        h.write_u64(v);
    }
    match splitmix64(h.finish()) {
        0 => 1,
        id => id,
    }
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Simulated seconds as integer ns (rounded; negative and NaN give 0).
pub fn sim_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 { (t_s * 1e9).round() as u64 } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_moves_forward() {
        let a = mono_now_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = mono_now_ns();
        assert!(b >= a + 2_000_000, "{a} {b}");
    }

    #[test]
    fn run_ids_differ() {
        let ids: std::collections::HashSet<u64> = (0..1000).map(|_| new_run_id()).collect();
        assert_eq!(ids.len(), 1000);
        assert!(!ids.contains(&0));
    }

    #[test]
    fn sim_time_rounds_to_ns() {
        assert_eq!(sim_ns(12.34), 12_340_000_000);
        assert_eq!(sim_ns(1e-9), 1);
        assert_eq!(sim_ns(-1.0), 0);
        assert_eq!(sim_ns(f64::NAN), 0);
    }
}
