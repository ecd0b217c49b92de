//! Performance regression guard that does not depend on the machine's speed (the performance issue):
//! the work the engine does per sphere-step on fixed cases — pairs in the neighbour list, contact-kernel
//! calls, wall queries, neighbour-list builds — is counted and bounded. Same seed, same counts on every
//! machine and thread count, so a bound can sit close to the recorded value: an accidental change that
//! makes the engine do more work (a skin that is ignored, a list that keeps pairs it should not, walls
//! queried that cannot be reached, rebuilds every step) fails here. What the counts cannot see — slower
//! code doing the same work — the instruction-count guard (`crates/cli/tests/instruction_guard.rs`) does.

use canetwin_dem::bench::BenchCase;

/// Work per sphere-step, averaged over the measured steps.
#[derive(Debug)]
struct Work {
    listed_pairs: f64,
    kernel_calls: f64,
    wall_queries: f64,
    builds: u64,
}

fn measure(case: BenchCase, settle: u64, steps: u64) -> Work {
    let mut w = case.build(1);
    for _ in 0..settle {
        w.step();
    }
    let builds0 = w.stats().list_builds;
    let (mut listed, mut calls, mut walls, mut sphere_steps) = (0usize, 0usize, 0usize, 0usize);
    for _ in 0..steps {
        w.step();
        let s = w.stats();
        listed += s.listed_pairs;
        calls += s.pair_contacts + s.wall_contacts;
        walls += s.wall_candidates;
        sphere_steps += w.sphere_count();
    }
    let builds = w.stats().list_builds - builds0;
    let per = |x: usize| x as f64 / sphere_steps as f64;
    Work { listed_pairs: per(listed), kernel_calls: per(calls), wall_queries: per(walls), builds }
}

/// Recorded values (seed 1) and the bounds: 10 % above the recorded work and list builds (+1).
fn check(name: &str, got: &Work, rec: &Work) {
    println!("{name}: measured {got:?}\n{name}: recorded {rec:?}");
    let over = |g: f64, r: f64| g > 1.10 * r;
    assert!(!over(got.listed_pairs, rec.listed_pairs), "{name}: listed pairs per sphere-step grew: {got:?} vs {rec:?}");
    assert!(
        !over(got.kernel_calls, rec.kernel_calls),
        "{name}: contact-kernel calls per sphere-step grew: {got:?} vs {rec:?}"
    );
    assert!(!over(got.wall_queries, rec.wall_queries), "{name}: wall queries per sphere-step grew: {got:?} vs {rec:?}");
    assert!(
        got.builds <= rec.builds + rec.builds / 10 + 1,
        "{name}: the list is rebuilt more often: {got:?} vs {rec:?}"
    );
}

/// The collapse of the lattice (many rebuilds, walls hit) and the settled bed (the timed phase of
/// `canetwin bench`).
fn both(case: BenchCase, name: &str, collapse: Work, settled: Work) {
    check(&format!("{name} collapsing"), &measure(case, 0, 4_000), &collapse);
    check(&format!("{name} settled"), &measure(case, 25_000, 2_000), &settled);
}

#[test]
fn box600_work_per_sphere_step_stays_bounded() {
    // Recorded on 2026-12-14 (commit after 208ce16).
    let collapse = Work { listed_pairs: 2.519, kernel_calls: 0.4334, wall_queries: 0.3819, builds: 19 };
    let settled = Work { listed_pairs: 4.007, kernel_calls: 2.449, wall_queries: 0.4417, builds: 1 };
    both(BenchCase::Box600, "box600", collapse, settled);
}

#[test]
fn clump200_work_per_sphere_step_stays_bounded() {
    // Recorded on 2026-12-23 (the lattice moved a bounding radius from the walls, as the peer's).
    let collapse = Work { listed_pairs: 2.167, kernel_calls: 0.2961, wall_queries: 0.2603, builds: 14 };
    let settled = Work { listed_pairs: 4.605, kernel_calls: 1.517, wall_queries: 0.525, builds: 0 };
    both(BenchCase::Clump200, "clump200", collapse, settled);
}
