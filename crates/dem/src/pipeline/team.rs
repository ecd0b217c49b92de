//! A persistent team of worker threads with spin-then-park waiting, for the DEM's per-step phases.
//!
//! Why not rayon alone: a DEM step of 600 spheres is ~40 µs of work split into three phases with a
//! barrier between each; rayon's fork–join here cost ~15 µs per phase (its idle workers yield to the
//! OS and fall asleep between phases), which made two threads slower than one. The team's workers spin
//! on an epoch counter for a short while (≈ 0.5 ms) before yielding and then parking, so a phase
//! starts within about a microsecond, and nothing burns CPU once the simulation stops stepping.
//!
//! The hand-off touches as few shared cache lines as it can: the job and its epoch share one line
//! that only the caller writes, each worker reports done in a line of its own, and a worker is
//! unparked only when it said it sleeps. (The first version kept a job mutex, the epoch and one shared
//! done counter in one line, which every party wrote; a bare run of two threads cost 3.2 µs where the
//! two vCPUs sit far apart, against 1.5–2.3 µs now, and ~1 µs either way where they sit close.)
//!
//! One of the engine's three pieces of `unsafe` (the others: the call of the batched contact law's AVX2
//! copy in `contact::batch`, run only where the CPU has AVX2, and the transposed scatter of pair
//! results in `pipeline::par`) is here: a job closure that borrows the caller's stack is
//! handed to the workers with its lifetime erased, through a cell that only the caller writes. This
//! is sound because [`Team::run`] does not return — and so the borrow does not end — until every
//! worker has finished the job and signalled so, and a worker reads the cell only between seeing a
//! new epoch and signalling that epoch done (the same argument as `std::thread::scope`).

use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// The job of one [`Team::run`], its lifetime erased (a raw pointer, so that it may dangle between
/// runs without ever being dereferenced).
type Job = *const (dyn Fn(usize) + Sync);

/// A value alone in its cache lines (128 bytes: two lines, as the adjacent-line prefetcher pairs them),
/// so that what one thread writes never shares a line with what another writes.
#[repr(align(128))]
struct Padded<T>(T);

/// What the caller writes and the workers read: the job and its epoch in one line, so that a worker
/// woken by the epoch finds the job in the same transfer.
struct Control {
    epoch: AtomicU64,
    job: UnsafeCell<Job>,
    quit: AtomicBool,
}

// SAFETY: `job` is written only by the caller in `Team::run` before it publishes a new epoch
// (Release) and read by workers only after they observed that epoch (Acquire) and before they report
// it done; the caller writes it again only after every worker reported the previous epoch done.
#[allow(unsafe_code)]
unsafe impl Sync for Control {}
// SAFETY: the pointer is only a hand-off of a `Sync` closure between threads (see above).
#[allow(unsafe_code)]
unsafe impl Send for Control {}

struct Shared {
    ctl: Padded<Control>,
    /// Per worker (index tid − 1): the last epoch it finished. Each in its own lines.
    done: Box<[Padded<AtomicU64>]>,
    /// Per worker: set while it sleeps (parked), so that the caller unparks only sleepers.
    sleeping: Box<[Padded<AtomicBool>]>,
    panicked: Padded<AtomicBool>,
}

/// A team of `size` threads: the caller plus `size − 1` workers.
///
/// One run costs the workers one cache-line transfer to learn of it (job and epoch share a line)
/// and the caller one per worker to learn it is done (each worker's flag in its own line); nothing
/// else is written by two threads. On a host whose two vCPUs sit far apart a transfer takes ~0.25 µs,
/// so a lock or a shared counter in the hand-off would cost microseconds per phase.
pub(crate) struct Team {
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
    size: usize,
    /// The caller's copy of the current epoch.
    epoch: std::cell::Cell<u64>,
}

const SPINS: u32 = 4096;
const YIELDS: u32 = 64;

impl Team {
    /// Starts `size − 1` worker threads.
    pub(crate) fn new(size: usize) -> Self {
        let size = size.max(1);
        let workers = size - 1;
        let shared = Arc::new(Shared {
            ctl: Padded(Control {
                epoch: AtomicU64::new(0),
                job: UnsafeCell::new(std::ptr::null::<fn(usize)>() as *const (dyn Fn(usize) + Sync)),
                quit: AtomicBool::new(false),
            }),
            done: (0..workers).map(|_| Padded(AtomicU64::new(0))).collect(),
            sleeping: (0..workers).map(|_| Padded(AtomicBool::new(false))).collect(),
            panicked: Padded(AtomicBool::new(false)),
        });
        let handles = (1..size)
            .map(|tid| {
                let s = shared.clone();
                std::thread::Builder::new()
                    .name(format!("canetwin-dem-{tid}"))
                    .spawn(move || worker(&s, tid))
                    .expect("cannot start a DEM worker thread")
            })
            .collect();
        Self { shared, handles, size, epoch: std::cell::Cell::new(0) }
    }

    /// Number of threads including the caller.
    pub(crate) fn size(&self) -> usize {
        self.size
    }

    /// Runs `job(tid)` for every `tid` in `0..size` (the caller runs `tid` 0) and returns when all are
    /// done. A panic in any of them is re-raised here.
    pub(crate) fn run(&self, job: &(dyn Fn(usize) + Sync)) {
        let s = &*self.shared;
        let e = self.epoch.get() + 1;
        self.epoch.set(e);
        #[allow(unsafe_code)]
        // SAFETY: every worker reported the previous epoch done (below, or none ran yet), so none reads
        // `job` now; the pointer is dereferenced only by workers that observe epoch `e`, before they
        // report it done, and this function does not return (ending the borrow of `job`) before all
        // of them did. The erased lifetime is the same argument as `std::thread::scope`'s.
        unsafe {
            *s.ctl.0.job.get() =
                std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static (dyn Fn(usize) + Sync)>(job) as Job;
        }
        s.ctl.0.epoch.store(e, Ordering::SeqCst);
        for (k, h) in self.handles.iter().enumerate() {
            // SeqCst on both sides: a worker about to sleep either sees the new epoch or is seen here.
            if s.sleeping[k].0.load(Ordering::SeqCst) {
                h.thread().unpark();
            }
        }
        let mine = catch_unwind(AssertUnwindSafe(|| job(0)));
        for d in s.done.iter() {
            let mut spins = 0u32;
            while d.0.load(Ordering::Acquire) != e {
                spins = spins.saturating_add(1);
                if spins < SPINS {
                    std::hint::spin_loop();
                } else {
                    std::thread::yield_now();
                }
            }
        }
        if let Err(p) = mine {
            std::panic::resume_unwind(p);
        }
        if s.panicked.0.swap(false, Ordering::AcqRel) {
            panic!("a DEM worker thread panicked");
        }
    }
}

fn worker(s: &Shared, tid: usize) {
    let mut seen = 0u64;
    let ctl = &s.ctl.0;
    loop {
        let mut spins = 0u32;
        loop {
            let e = ctl.epoch.load(Ordering::Acquire);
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
                let sleeping = &s.sleeping[tid - 1].0;
                sleeping.store(true, Ordering::SeqCst);
                if ctl.epoch.load(Ordering::SeqCst) == seen {
                    std::thread::park_timeout(Duration::from_micros(500));
                }
                sleeping.store(false, Ordering::Relaxed);
            }
        }
        if ctl.quit.load(Ordering::Acquire) {
            return;
        }
        #[allow(unsafe_code)]
        // SAFETY: epoch `seen` was published after its job was written, and the caller keeps the job
        // alive until this worker reports `seen` done (see `Team::run`).
        let job: &(dyn Fn(usize) + Sync) = unsafe { &**ctl.job.get() };
        if catch_unwind(AssertUnwindSafe(|| job(tid))).is_err() {
            s.panicked.0.store(true, Ordering::Release);
        }
        s.done[tid - 1].0.store(seen, Ordering::Release);
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        let s = &*self.shared;
        s.ctl.0.quit.store(true, Ordering::Release);
        s.ctl.0.epoch.store(self.epoch.get() + 1, Ordering::SeqCst);
        for h in &self.handles {
            h.thread().unpark();
        }
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

/// One thread's part and, once run, its result.
type Slot<P, R> = Mutex<(Option<P>, Option<R>)>;

/// Applies `f` to every part, one part per team thread (serially when there is no team or one part),
/// and returns the results in part order.
pub(crate) fn map_parts<P: Send, R: Send>(team: Option<&Team>, parts: Vec<P>, f: impl Fn(P) -> R + Sync) -> Vec<R> {
    match team {
        Some(t) if parts.len() > 1 => {
            assert!(parts.len() <= t.size(), "more parts than threads");
            // One slot per thread, each in its own lines: a part and its result cross between two
            // cores once each.
            let slots: Vec<Padded<Slot<P, R>>> =
                parts.into_iter().map(|p| Padded(Mutex::new((Some(p), None)))).collect();
            t.run(&|tid| {
                if let Some(slot) = slots.get(tid) {
                    let mut g = slot.0.lock().expect("part slot");
                    if let Some(p) = g.0.take() {
                        g.1 = Some(f(p));
                    }
                }
            });
            slots.into_iter().map(|m| m.0.into_inner().expect("part slot").1.expect("every part ran")).collect()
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
        for w in [0usize, 1000, 5000, 20000] {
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
