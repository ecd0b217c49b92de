use canetwin_diagnose::data::Observed;
use canetwin_diagnose::fill::{FillContext, discrepancies};
use canetwin_diagnose::hidden::{TruthRun, truth_trial};
use canetwin_diagnose::sim::{SimSetup, defaults};
use canetwin_meter::extensions::Extensions;
use canetwin_meter::surrogate::Baseline;
fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let n: u64 = a[0].parse().unwrap();
    let setup = SimSetup::embedded().unwrap();
    let (sur, _) = setup.twin.config.surrogate(&setup.twin.source).unwrap();
    let (pitch, teeth, magnets) = defaults(&setup);
    let mut ps = Vec::new();
    for seed in 1..=n {
        let run = TruthRun { seed: 100 * seed + 7, ..TruthRun::default() };
        let t = truth_trial(&setup, &Extensions::default(), &run).unwrap();
        let o = Observed::from_trial(&t, teeth, pitch, magnets);
        let fc = FillContext { model: &sur, baseline: Baseline::of(&setup.meter.config), angle_deg: o.angle_deg };
        let e = Extensions::default();
        let probs = fc.all_probabilities(&o.bars, &e);
        let marg = fc.marginal_probabilities(&o.bars, &e);
        let null = fc.time_null(&o.bars, &marg, &e, 999, 0x71AE);
        let d = discrepancies(&o.bars, &probs, &marg, Some(&null), o.rake_bars, o.teeth, 1.0);
        let p: Vec<String> = d.iter().map(|x| format!("{}={:.3}", x.dimension, x.p_value)).collect();
        println!("seed {seed}: {}", p.join(" "));
        ps.push(d.iter().map(|x| x.p_value).collect::<Vec<_>>());
    }
    for k in 0..4 {
        let mut v: Vec<f64> = ps.iter().map(|p| p[k]).collect();
        v.sort_by(f64::total_cmp);
        let below = |x: f64| v.iter().filter(|&&p| p < x).count();
        println!(
            "dim {k}: <0.01 {} <0.05 {} <0.2 {} <0.5 {} of {}",
            below(0.01),
            below(0.05),
            below(0.2),
            below(0.5),
            v.len()
        );
    }
}
