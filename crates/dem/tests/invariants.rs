//! Invariants of the engine: conservation laws, mass properties against an independent reference,
//! rolling friction against the torque balance, static equilibrium, and bitwise determinism across
//! thread counts.

use canetwin_dem::bench::BenchCase;
use canetwin_dem::dynamics::mass_properties_of_union;
use canetwin_dem::prelude::*;

fn one_material(e: f64, mu: f64, mu_r: f64) -> (MaterialTable, u16) {
    let mut mats = MaterialTable::new();
    let m = mats.add(Material::from_youngs(1e8, 0.3, 1000.0));
    mats.set_pair(m, m, PairParams { restitution: e, static_friction: mu, rolling_friction: mu_r });
    (mats, m)
}

fn sphere_at(w: &mut DemWorld, mat: u16, r: f64, p: Vec3, v: Vec3) {
    let t = w.add_template(ClumpTemplate::sphere(r, 1000.0));
    w.add_body(&BodySpec {
        template: t,
        material: mat,
        position: p,
        orientation: Quat::identity(),
        velocity: v,
        omega: Vec3::zeros(),
    });
}

/// A sphere bouncing on a plane under gravity with e = 1 and no friction keeps its total energy.
/// Velocity Verlet's energy error is bounded (no secular drift): after 20 bounces the energy measured
/// at the apexes stays within 1e-4 of the start.
#[test]
fn elastic_bouncing_conserves_energy() {
    let (mats, m) = one_material(1.0, 0.0, 0.0);
    let mut w = DemWorld::new(SimParams::new(2e-6), mats);
    w.add_fixed_wall("floor", WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() }, m);
    sphere_at(&mut w, m, 0.01, Vec3::new(0.0, 0.0, 0.03), Vec3::zeros());
    let e0 = w.kinetic_energy() + w.potential_energy();
    let mut bounces = 0;
    let mut last_vz = 0.0;
    let mut worst: f64 = 0.0;
    while bounces < 20 {
        w.step();
        let s = w.body_state_at(0);
        if last_vz > 0.0 && s.velocity.z <= 0.0 {
            bounces += 1;
            let e = w.kinetic_energy() + w.potential_energy();
            worst = worst.max(((e - e0) / e0).abs());
        }
        last_vz = s.velocity.z;
        assert!(w.time() < 5.0, "too few bounces");
    }
    assert!(worst < 1e-4, "energy error {worst}");
}

/// An asymmetric clump spinning freely keeps |L| exactly (L is integrated in the world frame) and its
/// rotational energy within 1e-6 over 10 s of tumbling near the unstable intermediate axis.
#[test]
fn torque_free_asymmetric_clump_conserves_angular_momentum_and_energy() {
    let (mats, m) = one_material(1.0, 0.0, 0.0);
    let mut p = SimParams::new(1e-4);
    p.gravity_mps2 = [0.0; 3];
    let mut w = DemWorld::new(p, mats);
    let t = w.add_template(ClumpTemplate::from_spheres(
        &[Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.02, 0.0, 0.0), Vec3::new(0.0, 0.012, 0.0)],
        &[0.01, 0.008, 0.006],
        1000.0,
        64,
    ));
    let tpl = w.template(t).clone();
    let (i1, i2, i3) = (tpl.principal_inertia.x, tpl.principal_inertia.y, tpl.principal_inertia.z);
    assert!(i1 < i2 && i2 < i3 && (i2 - i1) > 0.05 * i2, "not asymmetric: {i1} {i2} {i3}");
    w.add_body(&BodySpec {
        template: t,
        material: m,
        position: Vec3::zeros(),
        orientation: Quat::identity(),
        velocity: Vec3::zeros(),
        omega: Vec3::new(0.3, 20.0, 0.5),
    });
    let l0 = w.body_state_at(0).angular_momentum;
    let e0 = w.kinetic_energy();
    let mut max_e: f64 = 0.0;
    for _ in 0..100_000 {
        w.step();
        max_e = max_e.max(((w.kinetic_energy() - e0) / e0).abs());
    }
    let l1 = w.body_state_at(0).angular_momentum;
    assert!((l1 - l0).norm() <= 1e-12 * l0.norm(), "L drifted: {l0} → {l1}");
    assert!(max_e < 1e-6, "energy error {max_e}");
    // It did tumble: ω changed direction substantially (intermediate-axis instability).
    let w1 = w.body_state_at(0).omega;
    assert!(w1.angle(&Vec3::new(0.3, 20.0, 0.5)) > 0.1);
}

/// Reference mass properties of collinear overlapping spheres by 1-D integration of the solid of
/// revolution (independent of the engine's 3-D grid): r(z) = max_k √(R_k² − (z − z_k)²).
fn axisymmetric_reference(z: &[f64], r: &[f64], rho: f64) -> (f64, f64, f64) {
    let lo = z.iter().zip(r).map(|(a, b)| a - b).fold(f64::INFINITY, f64::min);
    let hi = z.iter().zip(r).map(|(a, b)| a + b).fold(f64::NEG_INFINITY, f64::max);
    let n = 200_000;
    let h = (hi - lo) / n as f64;
    let (mut m, mut mz, mut ia, mut it) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..n {
        let x = lo + (k as f64 + 0.5) * h;
        let rr = z.iter().zip(r).map(|(c, rk)| rk * rk - (x - c) * (x - c)).fold(0.0, f64::max);
        let dm = rho * std::f64::consts::PI * rr * h;
        m += dm;
        mz += dm * x;
        ia += 0.5 * dm * rr;
        it += dm * (0.25 * rr + x * x);
    }
    let c = mz / m;
    (m, ia, it - m * c * c)
}

#[test]
fn clump_inertia_of_three_overlapping_spheres_matches_reference() {
    // The paper's billet: d = 27.5 mm, L = 50 mm → centres at 0, ±11.25 mm, overlapping.
    let d = 0.0275;
    let off = 0.5 * (0.05 - d);
    let z = [-off, 0.0, off];
    let (m_ref, i_axial, i_trans) = axisymmetric_reference(&z, &[0.5 * d; 3], 244.67);
    let c: Vec<Vec3> = z.iter().map(|&x| Vec3::new(x, 0.0, 0.0)).collect();
    let mp = mass_properties_of_union(&c, &[0.5 * d; 3], 244.67, 96);
    // Midpoint grid error ~ (h/L)²: at 96 cells, well under 0.5 %.
    assert!((mp.mass_kg / m_ref - 1.0).abs() < 2e-3, "mass {} vs {m_ref}", mp.mass_kg);
    assert!((mp.inertia_kg_m2[(0, 0)] / i_axial - 1.0).abs() < 5e-3, "axial {} vs {i_axial}", mp.inertia_kg_m2[(0, 0)]);
    assert!(
        (mp.inertia_kg_m2[(1, 1)] / i_trans - 1.0).abs() < 5e-3,
        "transverse {} vs {i_trans}",
        mp.inertia_kg_m2[(1, 1)]
    );
    let t = ClumpTemplate::row(3, d, 0.05, 244.67, 96);
    assert!((t.principal_inertia.x / i_axial - 1.0).abs() < 5e-3);
    assert!((t.principal_inertia.z / i_trans - 1.0).abs() < 5e-3);
}

/// Type-A rolling friction: a sphere rolling without slip on a plane decelerates at
/// a = −μr g / (1 + I/(m R²)) = −(5/7) μr g (torque balance about the contact).
#[test]
fn rolling_sphere_decelerates_as_torque_balance_predicts() {
    let mu_r = 0.05;
    let (mats, m) = one_material(0.5, 0.8, mu_r);
    let mut w = DemWorld::new(SimParams::new(2e-6), mats);
    w.add_fixed_wall("floor", WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() }, m);
    let r = 0.01;
    let mass = 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let delta = (3.0 * mass * 9.81 / (4.0 * w.materials.constants(m, m).e_star * r.sqrt())).powf(2.0 / 3.0);
    sphere_at(&mut w, m, r, Vec3::new(0.0, 0.0, r - delta), Vec3::zeros());
    // Let it settle, then give it rolling velocity.
    for _ in 0..20_000 {
        w.step();
    }
    let v0 = 0.5;
    w.set_body_velocity(0, Vec3::new(v0, 0.0, 0.0), Vec3::new(0.0, v0 / r, 0.0));
    for _ in 0..5_000 {
        w.step();
    }
    let (t0, x0) = (w.time(), w.body_state_at(0).velocity.x);
    for _ in 0..50_000 {
        w.step();
    }
    let (t1, x1) = (w.time(), w.body_state_at(0).velocity.x);
    let a = (x1 - x0) / (t1 - t0);
    let expect = -5.0 / 7.0 * mu_r * 9.81;
    assert!((a / expect - 1.0).abs() < 0.02, "a = {a}, expected {expect}");
}

/// A bed of 100 spheres settles in a box; the floor carries its full weight.
#[test]
fn resting_bed_weighs_on_the_floor() {
    let (mats, m) = one_material(0.3, 0.5, 0.0);
    let mut w = DemWorld::new(SimParams::new(2e-5), mats);
    let floor = w.add_fixed_wall("floor", WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() }, m);
    for (p, n) in [
        (Vec3::zeros(), Vec3::x()),
        (Vec3::new(0.1, 0.0, 0.0), -Vec3::x()),
        (Vec3::zeros(), Vec3::y()),
        (Vec3::new(0.0, 0.1, 0.0), -Vec3::y()),
    ] {
        w.add_fixed_wall("side", WallShape::Plane { point: p, normal: n }, m);
    }
    let mut total = 0.0;
    for k in 0..100 {
        let (i, j, l) = (k % 4, (k / 4) % 4, k / 16);
        let r = 0.008 + 0.001 * ((k * 7) % 5) as f64 / 4.0;
        let p = Vec3::new(0.0125 + 0.025 * i as f64, 0.0125 + 0.025 * j as f64, 0.0125 + 0.025 * l as f64);
        sphere_at(&mut w, m, r, p, Vec3::zeros());
        total += 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r * 9.81;
    }
    for _ in 0..60_000 {
        w.step();
    }
    let body_floor = w.walls()[floor].body;
    let (f, _) = w.kinematic_load(body_floor);
    assert!(w.kinetic_energy() < 1e-9, "not settled: KE {}", w.kinetic_energy());
    assert!((-f.z / total - 1.0).abs() < 1e-3, "floor carries {} N of {total} N", -f.z);
}

/// Same configuration and seed give bitwise-identical states for 1, 2, 3 and 8 threads.
#[test]
fn thread_count_determinism_on_a_600_sphere_settling_box() {
    let hash = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut w = BenchCase::Box600.build(7);
            // Split the work finely so that every thread count really partitions it differently.
            w.set_parallel_grain(37);
            // The team on every step (no switching to one thread where that times faster).
            w.set_adaptive_threads(false);
            for _ in 0..3_000 {
                w.step();
            }
            assert!(w.stats().pair_contacts > 0);
            w.state_hash()
        })
    };
    let h1 = hash(1);
    for t in [2, 3, 8] {
        assert_eq!(hash(t), h1, "state differs with {t} threads");
    }
}

/// The neighbour-list skin only decides how often the list is rebuilt, never the physics: with the
/// contact histories carried correctly across rebuilds (and cleared when a contact opens), a settling
/// box gives bitwise the same bodies with a 0.5 mm skin (rebuilt every few steps) as with a 12 mm one.
/// (200 bodies: below the size at which the engine renumbers bodies spatially, which would change the
/// summation order and so the last bits.)
#[test]
fn skin_and_rebuild_schedule_do_not_change_the_result() {
    let run = |skin: f64| {
        let mut w = BenchCase::Box600.build(11);
        w.remove_bodies_where(|s| s.id >= 200);
        w.params.skin_m = Some(skin);
        for _ in 0..4_000 {
            w.step();
        }
        let builds = w.stats().list_builds;
        let bits: Vec<u64> = (0..w.body_count())
            .flat_map(|k| {
                let s = w.body_state_at(k);
                [s.position, s.velocity, s.omega]
                    .into_iter()
                    .flat_map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            })
            .collect();
        (bits, builds)
    };
    let (a, na) = run(0.0005);
    let (b, nb) = run(0.012);
    assert!(na > 5 * nb, "rebuild counts {na} vs {nb}");
    assert!(a == b, "results depend on the rebuild schedule");
}

/// A plain sphere's orientation enters nothing of its motion: with `sphere_orientation` off (the
/// default) it stays at its start and every other quantity of the run — positions, velocities,
/// angular velocities and momenta, contact forces and torques — is the same bits as with it on, where
/// the spheres do turn. Spheres of two sizes rolling, sliding and colliding on a plane with friction
/// and rolling friction, under both integrators, and one clump among them (which always rotates).
#[test]
fn plain_spheres_move_the_same_bits_whether_their_orientation_is_integrated_or_not() {
    for integrator in [Integrator::VelocityVerlet, Integrator::Euler] {
        let run = |orient: bool| {
            let (mats, m) = one_material(0.5, 0.4, 0.05);
            let mut p = SimParams::new(1e-5);
            p.integrator = integrator;
            p.contact.rolling = RollingModel::ConstantTorque;
            p.sphere_orientation = orient;
            let mut w = DemWorld::new(p, mats);
            w.add_fixed_wall("floor", WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() }, m);
            for k in 0..12 {
                let (r, x) = (if k % 2 == 0 { 0.01 } else { 0.014 }, 0.018 * k as f64);
                let v = Vec3::new(if k % 3 == 0 { 0.8 } else { -0.3 }, 0.1 * (k % 4) as f64, -0.2);
                sphere_at(&mut w, m, r, Vec3::new(x, 0.004 * (k % 3) as f64, r + 0.002 * (k % 2) as f64), v);
            }
            let t = w.add_template(ClumpTemplate::row(3, 0.02, 0.04, 1000.0, 32));
            w.add_body(&BodySpec {
                template: t,
                material: m,
                position: Vec3::new(0.1, 0.03, 0.02),
                orientation: Quat::identity(),
                velocity: Vec3::new(0.0, -0.5, -0.1),
                omega: Vec3::new(3.0, 0.0, 1.0),
            });
            for _ in 0..20_000 {
                w.step();
            }
            (0..w.body_count()).map(|k| w.body_state_at(k)).collect::<Vec<_>>()
        };
        let (off, on) = (run(false), run(true));
        let bits = |v: &Vec3| v.map(f64::to_bits);
        let mut turned = 0;
        for (a, b) in off.iter().zip(&on) {
            assert_eq!(a.id, b.id);
            for (x, y) in [
                (a.position, b.position),
                (a.velocity, b.velocity),
                (a.omega, b.omega),
                (a.angular_momentum, b.angular_momentum),
                (a.contact_force, b.contact_force),
                (a.contact_torque, b.contact_torque),
            ] {
                assert_eq!(bits(&x), bits(&y), "{integrator:?}, body {}", a.id);
            }
            if a.template == off.last().unwrap().template {
                // The clump rotates either way.
                assert_eq!(a.orientation.coords.map(f64::to_bits), b.orientation.coords.map(f64::to_bits));
                assert!(a.orientation.angle() > 0.1, "{integrator:?}: the clump turned");
            } else {
                assert_eq!(a.orientation, Quat::identity(), "{integrator:?}: a plain sphere's orientation stays");
                if b.orientation.angle() > 0.1 {
                    turned += 1;
                }
            }
        }
        assert!(turned >= 6, "{integrator:?}: with sphere_orientation on, {turned} of 12 spheres turned");
    }
}
