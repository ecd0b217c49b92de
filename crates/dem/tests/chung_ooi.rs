//! Chung & Ooi (2011, Granular Matter 13:643–656) benchmark tests 1–7 through the whole engine,
//! against the analytic values tabulated in spec/physics.md.
//!
//! Tolerances: tests 1–3 are held to the 1 %; the engine's discretisation error at the
//! automatic step (t_c/2000) is ~0.01 %, so 1 % is a generous bound that still catches any formula
//! slip (a wrong factor in E*, √(5/6) or the damping moves t_c or e by several percent). The sliding
//! tests 4–7 compare with rigid-body expressions that Mindlin compliance perturbs only near the
//! stick–slip transition, so they are held to 1 % well inside the sliding regime.

use canetwin_dem::config::Source;
use canetwin_dem::material::Material;
use canetwin_dem::verify::{
    ImpactConfig, ImpactContact, ImpactKind, impact_config, run_impact, sliding_expectation, sliding_threshold_deg,
};
use std::path::PathBuf;

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/impact")
}

fn load(name: &str) -> ImpactConfig {
    let src = Source::read(&config_dir().join(name)).unwrap();
    ImpactConfig::from_source(&src).unwrap()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn contact(e: f64, mu: f64) -> ImpactContact {
    ImpactContact { restitution: e, static_friction: mu, rolling_friction: 0.0, clamp_normal_force: false }
}

/// (config, t_c µs, F_max kN, δ_max µm) from spec/physics.md.
const TESTS_1_2: [(&str, f64, f64, f64); 4] = [
    ("test1_glass.toml", 40.34, 10.70, 274.1),
    ("test1_limestone.toml", 54.20, 7.108, 368.3),
    ("test2_aluminium.toml", 731.7, 11.37, 49.72),
    ("test2_magnesium.toml", 767.1, 7.233, 52.12),
];

#[test]
fn tests_1_and_2_match_hertz_within_one_percent() {
    for (name, tc, fmax, dmax) in TESTS_1_2 {
        let r = run_impact(&load(name));
        assert!(rel(r.contact_time_s * 1e6, tc) < 0.01, "{name}: t_c {} µs vs {tc}", r.contact_time_s * 1e6);
        assert!(
            rel(r.max_normal_force_n * 1e-3, fmax) < 0.01,
            "{name}: F_max {} kN vs {fmax}",
            r.max_normal_force_n * 1e-3
        );
        assert!(rel(r.max_overlap_m * 1e6, dmax) < 0.01, "{name}: δ_max {} µm vs {dmax}", r.max_overlap_m * 1e6);
        assert!(rel(r.restitution_normal, 1.0) < 0.01, "{name}: e = {}", r.restitution_normal);
    }
}

#[test]
fn test_3_restitution_equals_input_with_the_attractive_tail() {
    for name in ["test3_alumina.toml", "test3_cast_iron.toml"] {
        let base = load(name);
        for e in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0] {
            let mut c = base.clone();
            c.contact.restitution = e;
            let r = run_impact(&c);
            assert!(rel(r.restitution_normal, e) < 0.01, "{name}: input e {e}, output {}", r.restitution_normal);
            // t_c, F_max and δ_max of the elastic case hold within 1 % at e = 1.
            if e == 1.0 {
                assert!(rel(r.contact_time_s, r.analytic.contact_time_s) < 0.01);
                assert!(rel(r.max_normal_force_n, r.analytic.max_normal_force_n) < 0.01);
                assert!(rel(r.max_overlap_m, r.analytic.max_overlap_m) < 0.01);
            }
        }
    }
}

#[test]
fn test_3_clamped_normal_force_gives_the_published_higher_restitution() {
    let base = load("test3_alumina.toml");
    for (e_in, e_out) in [(0.5, 0.550), (0.6, 0.632), (0.7, 0.718)] {
        let mut c = base.clone();
        c.contact.restitution = e_in;
        c.contact.clamp_normal_force = true;
        let r = run_impact(&c);
        // The published values have 3 digits: ±0.003 absolute.
        assert!(
            (r.restitution_normal - e_out).abs() < 0.003,
            "clamped: e {e_in} → {} (expected {e_out})",
            r.restitution_normal
        );
    }
}

fn alumina() -> Material {
    Material::from_youngs(3.8e11, 0.23, 4000.0)
}

#[test]
fn test_4_oblique_impact_slides_above_32_5_degrees_and_dips_below_five_sevenths() {
    let (mu, e) = (0.092, 0.98);
    let threshold = sliding_threshold_deg(mu, e);
    assert!((threshold - 32.5).abs() < 0.1, "threshold {threshold}");
    let mut small_angle_min = f64::INFINITY;
    for angle in [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, 60.0, 70.0, 80.0, 85.0] {
        let c = impact_config(ImpactKind::SpherePlane, 0.0025, 3.9, angle, alumina(), contact(e, mu));
        let r = run_impact(&c);
        let et = r.tangential_restitution.unwrap();
        if angle >= 40.0 {
            let (et_x, w_x) = sliding_expectation(mu, e, angle, 3.9, 0.0025);
            assert!((et - et_x).abs() < 0.01, "{angle}°: e_t {et} vs {et_x}");
            assert!(
                rel(r.rebound_angular_velocity_radps, w_x) < 0.01,
                "{angle}°: ω' {} vs {w_x}",
                r.rebound_angular_velocity_radps
            );
        }
        if angle <= 15.0 {
            small_angle_min = small_angle_min.min(et);
        }
        if angle == 60.0 {
            // spec: e.g. 60°: e_t 0.895, ω' 355 rad/s.
            assert!((et - 0.895).abs() < 0.003, "60°: {et}");
            assert!((r.rebound_angular_velocity_radps.abs() - 355.0).abs() < 2.0);
        }
    }
    // Rigid rolling would give e_t = 5/7 at small angles; Mindlin's tangential compliance makes the
    // contact recoil, and e_t dips below it.
    assert!(small_angle_min < 5.0 / 7.0 - 0.01, "no dip below 5/7: min e_t {small_angle_min}");
}

#[test]
fn test_5_gross_sliding_recoil_follows_psi2_equals_psi1_minus_7() {
    let steel = Material::from_youngs(2.08e11, 0.3, 7850.0);
    let (mu, vn, r) = (0.3, 5.0, 1e-5);
    for vt in [12.0_f64, 20.0, 35.0, 50.0, 70.0] {
        let speed = (vn * vn + vt * vt).sqrt();
        let angle = (vt / vn).atan().to_degrees();
        let res = run_impact(&impact_config(ImpactKind::SpherePlane, r, speed, angle, steel.clone(), contact(1.0, mu)));
        let psi1 = vt / (mu * vn);
        assert!(psi1 > 7.0);
        let psi2 = res.contact_point_velocity_mps[1] / (mu * vn);
        assert!((psi2 - (psi1 - 7.0)).abs() < 0.01 * psi1, "Ψ1 {psi1}: Ψ2 {psi2} vs {}", psi1 - 7.0);
        let spin = r * res.rebound_angular_velocity_radps / (mu * vn);
        assert!((spin - 5.0).abs() < 0.05, "Ψ1 {psi1}: Rω'/(μ v_n) = {spin}");
    }
}

/// Test 6. The rigid-body expectation β = χ − 1 assumes the friction impulse μ (1+e) m v_n. With the
/// attractive tail (EDEM's default, no clamp) the Coulomb limit μ|F_n| also acts while F_n < 0, so
/// the friction impulse is μ∫|F_n|dt, larger than μ(1+e) m v_n by 2μ∫|F_n<0|dt; then β = χ' − 1 with
/// χ' = 3.5 μ ∫|F_n|dt / (m v_st). With the clamp there is no tail and the textbook χ holds with the
/// measured e. Both are asserted.
#[test]
fn test_6_spinning_sphere_slip_ratio_is_chi_minus_one_in_rigid_sliding() {
    let (mu, e, vn, r) = (0.4, 0.5, 0.2, 0.1);
    for m in [Material::from_youngs(7.0e10, 0.30, 2699.0), Material::from_youngs(2.5e9, 0.40, 1000.0)] {
        let mass = m.density_kg_m3 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        for spin in [5.0, 8.0, 12.0, 21.0] {
            let v_st = r * spin;
            for clamp in [true, false] {
                let mut c = impact_config(ImpactKind::SpherePlane, r, vn, 0.0, m.clone(), contact(e, mu));
                c.impact.spin_radps = spin;
                c.contact.clamp_normal_force = clamp;
                let res = run_impact(&c);
                // Contact-point tangential velocity v_x − R ω_y: −v_st before; β = −after/before.
                let [before, after] = res.contact_point_velocity_mps;
                assert!(rel(-before, v_st) < 1e-12);
                let beta = -after / before;
                let impulse_per_mass = if clamp {
                    (1.0 + res.restitution_normal) * vn
                } else {
                    res.history.iter().map(|h| h.normal_force_n.abs()).sum::<f64>() * res.time_step_s / mass
                };
                let chi = 3.5 * mu * impulse_per_mass / v_st;
                assert!(chi < 1.0, "spin {spin}: χ = {chi} is not in rigid sliding");
                assert!((beta - (chi - 1.0)).abs() < 0.01, "spin {spin}, clamp {clamp}: β {beta} vs χ−1 {}", chi - 1.0);
                if clamp {
                    // The textbook χ with the input e differs only through e_out (0.5 → 0.55).
                    let chi_rigid = 3.5 * mu * (1.0 + e) * vn / v_st;
                    assert!((beta - (chi_rigid - 1.0)).abs() < 3.5 * mu * 0.06 * vn / v_st + 0.01);
                }
            }
        }
    }
}

#[test]
fn test_7_opposite_spins_leave_no_tangential_velocity() {
    let al = Material::from_youngs(7.0e10, 0.30, 2699.0);
    for spin in [0.175, 2.0, 10.0, 22.0] {
        let mut c = impact_config(ImpactKind::SphereSphere, 0.1, 0.2, 0.0, al.clone(), contact(0.5, 0.4));
        c.impact.spin_radps = spin;
        let r = run_impact(&c);
        assert!(r.tangential_velocity_mps[1].abs() < 1e-9, "spin {spin}: v_t' {}", r.tangential_velocity_mps[1]);
        assert!(rel(r.restitution_normal, 0.5) < 0.01);
    }
}

#[test]
fn shipped_configs_of_tests_3_to_7_load_and_run() {
    for name in ["test4_alumina_60deg.toml", "test5_steel.toml", "test6_nylon_spin.toml", "test7_spinning_pair.toml"] {
        let r = run_impact(&load(name));
        assert!(r.contact_time_s > 0.0 && r.restitution_normal > 0.0, "{name}");
    }
}
