//! A persistent team of worker threads with spin-then-park waiting, for the DEM's per-step phases.
//!
//! Why not rayon alone: a DEM step of 600 spheres is ~40 µs of work split into three phases with a
//! barrier between each; rayon's fork–join here cost ~15 µs per phase (its idle workers yield to the
//! OS and fall asleep between phases), which made two threads slower than one. The team's workers spin
//! on an epoch counter for a short while (≈ 0.5 ms) before yielding and then parking, so a phase
//! starts within about a microsecond, and nothing burns CPU once the simulation stops stepping.
//!
//! One of the engine's three pieces of `unsafe` (the others: the call of the batched contact law's AVX2
//! copy in `contact::batch`, run only where the CPU has AVX2, and the transposed scatter of pair
//! results in `pipeline::par`) is here: a job closure that borrows the caller's stack is
//! handed to the workers with its lifetime erased. This is sound because [`Team::run`] does not
//! return — and so the borrow does not end — until every worker has finished the job and signalled
//! so, and the job slot is cleared before returning (the same argument as `std::thread::scope`).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

type Job = &'static (dyn Fn(usize) + Sync);

struct Shared {
    job: Mutex<Option<Job>>,
    epoch: AtomicU64,
    done: AtomicUsize,
    quit: AtomicBool,
    panicked: AtomicBool,
}

/// A team of `size` threads: the caller plus `size − 1` workers.
pub(crate) struct Team {
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
    size: usize,
}

const SPINS: u32 = 4096;
const YIELDS: u32 = 64;

impl Team {
    /// Starts `size − 1` worker threads.
    pub(crate) fn new(size: usize) -> Self {
        let shared = Arc::new(Shared {
            job: Mutex::new(None),
            epoch: AtomicU64::new(0),
            done: AtomicUsize::new(0),
            quit: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
        });
        let handles = (1..size.max(1))
            .map(|tid| {
                let s = shared.clone();
                std::thread::Builder::new()
                    .name(format!("canetwin-dem-{tid}"))
                    .spawn(move || worker(&s, tid))
                    .expect("cannot start a DEM worker thread")
            })
            .collect();
        Self { shared, handles, size: size.max(1) }
    }

    /// Number of threads including the caller.
    pub(crate) fn size(&self) -> usize {
        self.size
    }

    /// Runs `job(tid)` for every `tid` in `0..size` (the caller runs `tid` 0) and returns when all are
    /// done. A panic in any of them is re-raised here.
    pub(crate) fn run(&self, job: &(dyn Fn(usize) + Sync)) {
        #[allow(unsafe_code)]
        // SAFETY: see the module docs — the reference is only used by workers between the epoch bump
        // below and their `done` increment, and this function waits for all `done` increments and
        // clears the slot before the borrow of `job` ends.
        let erased: Job = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), Job>(job) };
        *self.shared.job.lock().expect("team job slot") = Some(erased);
        self.shared.done.store(0, Ordering::Release);
        self.shared.epoch.fetch_add(1, Ordering::AcqRel);
        for h in &self.handles {
            h.thread().unpark();
        }
        let mine = catch_unwind(AssertUnwindSafe(|| job(0)));
        let others = self.size - 1;
        let mut spins = 0u32;
        while self.shared.done.load(Ordering::Acquire) < others {
            spins = spins.saturating_add(1);
            if spins < SPINS {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        *self.shared.job.lock().expect("team job slot") = None;
        if let Err(p) = mine {
            std::panic::resume_unwind(p);
        }
        if self.shared.panicked.swap(false, Ordering::AcqRel) {
            panic!("a DEM worker thread panicked");
        }
    }
}

fn worker(s: &Shared, tid: usize) {
    let mut seen = 0u64;
    loop {
        let mut spins = 0u32;
        loop {
            if s.quit.load(Ordering::Acquire) {
                return;
            }
            let e = s.epoch.load(Ordering::Acquire);
            if e != seen {
                seen = e;
                break;
            }
            spins = spins.saturating_add(1);
            if spins < SPINS {
                std::hint::spin_loop();
            } else if spins < SPINS + YIELDS {
                std::thread::yield_now();
            } else {
                std::thread::park_timeout(Duration::from_micros(500));
            }
        }
        let job = *s.job.lock().expect("team job slot");
        if let Some(j) = job
            && catch_unwind(AssertUnwindSafe(|| j(tid))).is_err()
        {
            s.panicked.store(true, Ordering::Release);
        }
        s.done.fetch_add(1, Ordering::AcqRel);
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::Release);
        for h in &self.handles {
            h.thread().unpark();
        }
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

/// Applies `f` to every part, one part per team thread (serially when there is no team or one part),
/// and returns the results in part order.
pub(crate) fn map_parts<P: Send, R: Send>(team: Option<&Team>, parts: Vec<P>, f: impl Fn(P) -> R + Sync) -> Vec<R> {
    match team {
        Some(t) if parts.len() > 1 => {
            assert!(parts.len() <= t.size(), "more parts than threads");
            let n = parts.len();
            let slots: Vec<Mutex<Option<P>>> = parts.into_iter().map(|p| Mutex::new(Some(p))).collect();
            let results: Vec<Mutex<Option<R>>> = (0..n).map(|_| Mutex::new(None)).collect();
            t.run(&|tid| {
                if tid < n {
                    let p = slots[tid].lock().expect("part slot").take();
                    if let Some(p) = p {
                        let r = f(p);
                        *results[tid].lock().expect("result slot") = Some(r);
                    }
                }
            });
            results.into_iter().map(|m| m.into_inner().expect("result slot").expect("every part ran")).collect()
        }
        _ => parts.into_iter().map(f).collect(),
    }
}

/// As [`map_parts`], with the time (s) each part took on its thread beside its result (zero when
/// the parts run serially, where there is nothing to balance): what [`crate::DemWorld`] balances its
/// phases by.
pub(crate) fn map_parts_timed<P: Send, R: Send>(
    team: Option<&Team>,
    parts: Vec<P>,
    f: impl Fn(P) -> R + Sync,
) -> Vec<(R, f64)> {
    if team.is_none() || parts.len() < 2 {
        return parts.into_iter().map(|p| (f(p), 0.0)).collect();
    }
    map_parts(team, parts, |p| {
        let t0 = std::time::Instant::now();
        let r = f(p);
        (r, t0.elapsed().as_secs_f64())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn team_runs_every_part_once_in_order() {
        let t = Team::new(3);
        for round in 0..1000 {
            let r = map_parts(Some(&t), vec![1, 2, 3], |x| x * 10 + round);
            assert_eq!(r, vec![10 + round, 20 + round, 30 + round]);
        }
        let r = map_parts(Some(&t), vec![5], |x| x + 1);
        assert_eq!(r, vec![6]);
    }

    #[test]
    fn worker_panic_is_reported() {
        let t = Team::new(2);
        let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
            map_parts(Some(&t), vec![0, 1], |x| if x == 1 { panic!("boom") } else { x })
        }));
        assert!(r.is_err());
        // The team still works afterwards.
        assert_eq!(map_parts(Some(&t), vec![1, 2], |x| x), vec![1, 2]);
    }
}

#[cfg(test)]
mod timing {
    use super::*;

    /// `cargo test --release -p canetwin-dem team_speed -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn team_speed() {
        let work = |n: usize| {
            let mut x = 1.0f64;
            for i in 0..n {
                x = x * 1.000_000_1 + i as f64 * 1e-9;
            }
            x
        };
        let t = Team::new(2);
        for w in [1000usize, 5000, 20000] {
            let iters = 20000;
            let t0 = std::time::Instant::now();
            let mut s = 0.0;
            for _ in 0..iters {
                s += work(2 * w);
            }
            let serial = t0.elapsed().as_secs_f64() / iters as f64;
            let t0 = std::time::Instant::now();
            for _ in 0..iters {
                s += map_parts(Some(&t), vec![w, w], work).iter().sum::<f64>();
            }
            let par = t0.elapsed().as_secs_f64() / iters as f64;
            println!("work {w}: serial {:.2} µs, team {:.2} µs ({s:e})", serial * 1e6, par * 1e6);
        }
    }
}
