use canetwin_diagnose::data::Observed;
use canetwin_diagnose::signals::{Spectrum, hall_stats};
use canetwin_diagnose::sim::{Reference, SimSetup, defaults};
fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let setup = SimSetup::embedded().unwrap();
    let (pitch, teeth, magnets) = defaults(&setup);
    let t = canetwin_trial::Trial::read(&a[0]).unwrap();
    let o = Observed::from_trial(&t, teeth, pitch, magnets);
    let h = hall_stats(&o);
    println!("data: intervals {} long {} short {} jitter {:.4}", h.intervals, h.long, h.short, h.jitter);
    let r = Reference::of_baseline(&setup, &o, 8, 9000).unwrap();
    println!(
        "ref: intervals {} long_rate {:.2e} short_rate {:.2e} jitter {:.4}",
        r.intervals, r.long_rate, r.short_rate, r.jitter
    );
    let d = o.drive.as_ref().unwrap();
    let s = Spectrum::welch(&d.pressure_pa, d.dt_s);
    let mut zs: Vec<(f64, f64)> = (0..s.freqs_hz.len()).map(|j| (r.spectral_z(&s, j, 0.0), s.freqs_hz[j])).collect();
    zs.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("top z {:?}", &zs[..5]);
    for k in 0..8 {
        let o2 = o.clone();
        let _ = o2;
        let _ = k;
    }
}
