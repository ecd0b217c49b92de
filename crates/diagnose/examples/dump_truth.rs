use canetwin_diagnose::hidden::{TruthRun, draw_case, truth_trial};
use canetwin_diagnose::sim::SimSetup;
fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let m = &a[0];
    let seed: u64 = a[1].parse().unwrap();
    let setup = SimSetup::embedded().unwrap();
    let truth = draw_case(m, seed).unwrap();
    let run = TruthRun { seed: 100 * seed + 7, ..TruthRun::default() };
    let t = truth_trial(&setup, &truth, &run).unwrap();
    t.write(&a[2]).unwrap();
}
