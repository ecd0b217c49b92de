//! Measures a pile written by another DEM code with the repose test's own measuring code.
//!
//! `cargo run --release -p canetwin-meter --example measure_dump -- FILE.dump`
//!
//! FILE is a LAMMPS/LIGGGHTS `write_dump ... custom id type radius x y z ...` of three-sphere billets
//! whose spheres have consecutive ids (as `fix insert/pack` of a multisphere template creates them).
//! Prints the measurement as one JSON line (angles in degrees, lengths in metres).
use canetwin_dem::math::Vec3;
use canetwin_meter::config::Measure;
use canetwin_meter::repose::measure_pile;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).ok_or("usage: measure_dump FILE.dump")?;
    let text = std::fs::read_to_string(&path)?;
    let mut lines = text.lines().enumerate();
    let mut spheres: Vec<(u64, Vec3, f64)> = Vec::new();
    while let Some((_, l)) = lines.next() {
        if l.starts_with("ITEM: ATOMS") {
            if !l.starts_with("ITEM: ATOMS id type radius x y z") {
                return Err(format!("{path}: columns must start with id type radius x y z, found {l:?}").into());
            }
            for (n, row) in lines.by_ref() {
                let f: Vec<f64> = row
                    .split_whitespace()
                    .map(str::parse)
                    .collect::<Result<_, _>>()
                    .map_err(|e| format!("{path}:{}: {e} in {row:?}", n + 1))?;
                if f.len() < 6 {
                    return Err(format!("{path}:{}: {} columns, need 6: {row:?}", n + 1, f.len()).into());
                }
                spheres.push((f[0] as u64, Vec3::new(f[3], f[4], f[5]), f[2]));
            }
        }
    }
    spheres.sort_by_key(|s| s.0);
    if spheres.is_empty() {
        return Err(format!("{path}: no ITEM: ATOMS section with spheres").into());
    }
    if !spheres.len().is_multiple_of(3) {
        return Err(format!("{path}: {} spheres, not a multiple of 3", spheres.len()).into());
    }
    let mut billets = Vec::new();
    let mut worst_gap: f64 = 0.0;
    for b in spheres.chunks(3) {
        let sph: Vec<(Vec3, f64)> = b.iter().map(|s| (s.1, s.2)).collect();
        let com = (sph[0].0 + sph[1].0 + sph[2].0) / 3.0;
        worst_gap = worst_gap.max((sph[0].0 - sph[1].0).norm()).max((sph[2].0 - sph[1].0).norm());
        billets.push((com, sph));
    }
    if worst_gap > 0.013 {
        return Err(format!("{path}: consecutive ids are not one billet (sphere spacing {worst_gap:.4} m)").into());
    }
    let p = measure_pile(&billets, (0.0, 0.0), &Measure::default())?;
    // The pile's numbers, without the profiles' points.
    let json = serde_json::json!({
        "billets": billets.len(),
        "angle_deg": p.angle_deg,
        "angle_sd_deg": p.angle_sd_deg,
        "angle_single_slice_deg": p.angle_single_slice_deg,
        "angle_height_radius_deg": p.angle_height_radius_deg,
        "pile_height_m": p.pile_height_m,
        "pile_radius_m": p.pile_radius_m,
    });
    println!("{json}");
    Ok(())
}
