//! Prints the bitwise state hash of a benchmark case after settling and timed steps, and where the
//! timed steps' time went, to check that a change meant to be speed-only leaves every bit of the
//! results unchanged:
//! `RAYON_NUM_THREADS=1 cargo run --release -p canetwin-dem --example state_hash -- box600 25000 20000`.

use canetwin_dem::bench::BenchCase;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let case = args.get(1).and_then(|s| BenchCase::from_name(s)).unwrap_or(BenchCase::Box600);
    let settle: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(25_000);
    let steps: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    let mut w = case.build(1);
    for _ in 0..settle {
        w.step();
    }
    w.reset_timers();
    let t = std::time::Instant::now();
    for _ in 0..steps {
        w.step();
    }
    let s = t.elapsed().as_secs_f64();
    let tm = w.timers();
    let st = w.stats();
    let us = |x: f64| x / steps as f64 * 1e6;
    println!(
        "{} {}+{} steps: state {:016x}, {:.3} M sphere-steps/s; µs/step: first half {:.1}, integrate {:.1}, lists {:.1}, contacts {:.1}, other {:.1}",
        case.name(),
        settle,
        steps,
        w.state_hash(),
        w.sphere_count() as f64 * steps as f64 / s / 1e6,
        us(tm.first_half_s),
        us(tm.integrate_s),
        us(tm.neighbor_s),
        us(tm.contacts_s),
        us(tm.other_s),
    );
    println!(
        "last step: {} listed pairs, {} pair contacts, {} wall contacts of {} wall queries, {} list builds",
        st.listed_pairs, st.pair_contacts, st.wall_contacts, st.wall_candidates, st.list_builds
    );
}
