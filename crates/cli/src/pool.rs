//! Independent runs in parallel: a few at a time on scoped threads, each with its own rayon pool, the
//! first error or a Ctrl-C stopping the rest.

use crate::progress;
use anyhow::Result;
use std::sync::Mutex;

/// Runs `f` on every item of `work`, `jobs` at a time, advancing `pb` per finished item. `f` returns
/// `Ok(None)` when it was interrupted (Ctrl-C): no further item starts. The first error stops the others
/// from starting and is returned. Results come back in completion order.
pub fn run_parallel<W: Send, R: Send>(
    work: Vec<W>,
    jobs: usize,
    pb: &indicatif::ProgressBar,
    f: impl Fn(W) -> Result<Option<R>> + Sync,
) -> Result<Vec<R>> {
    let n = work.len();
    let queue = Mutex::new(work.into_iter());
    let results: Mutex<Vec<R>> = Mutex::new(Vec::new());
    let failure: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(n) {
            s.spawn(|| {
                loop {
                    if progress::interrupted() || stop.load(std::sync::atomic::Ordering::Relaxed) {
                        return;
                    }
                    let Some(item) = queue.lock().ok().and_then(|mut q| q.next()) else { return };
                    match f(item) {
                        Ok(Some(r)) => {
                            if let Ok(mut v) = results.lock() {
                                v.push(r);
                            }
                            pb.inc(1);
                        }
                        Ok(None) => {
                            stop.store(true, std::sync::atomic::Ordering::Relaxed);
                            return;
                        }
                        Err(e) => {
                            if let Ok(mut slot) = failure.lock() {
                                slot.get_or_insert(e);
                            }
                            stop.store(true, std::sync::atomic::Ordering::Relaxed);
                            return;
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    results.into_inner().map_err(|_| anyhow::anyhow!("a run panicked"))
}
