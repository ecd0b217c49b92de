//! Walls, meshes, kinematic bodies, factories and removal.

use canetwin_dem::prelude::*;
use std::sync::Arc;

fn table() -> (MaterialTable, u16) {
    let mut mats = MaterialTable::new();
    let m = mats.add(Material::from_shear(1.08e7, 0.344, 244.67));
    mats.set_pair(m, m, PairParams { restitution: 0.5, static_friction: 0.35, rolling_friction: 0.0 });
    (mats, m)
}

/// Adds a sphere of the billet material (r = 12.5 mm) at rest.
fn sphere_at_rest(w: &mut DemWorld, m: u16, position: Vec3) {
    let t = w.add_template(ClumpTemplate::sphere(0.0125, 244.67));
    w.add_body(&BodySpec {
        template: t,
        material: m,
        position,
        orientation: Quat::identity(),
        velocity: Vec3::zeros(),
        omega: Vec3::zeros(),
    });
}

/// Settles one body (a sphere or the paper's 3-sphere billet, lying flat) on `floor` and returns the
/// floor's load (N) and the body's final height (m).
fn rest_on(floor: WallShape, clump: bool, x: f64, y: f64) -> (Vec3, f64, usize) {
    let (mats, m) = table();
    let mut w = DemWorld::new(SimParams::new(2e-5), mats);
    let f = w.add_fixed_wall("floor", floor, m);
    let tpl =
        if clump { ClumpTemplate::row(3, 0.0275, 0.05, 244.67, 64) } else { ClumpTemplate::sphere(0.0125, 244.67) };
    let r = tpl.radii[0];
    let t = w.add_template(tpl);
    w.add_body(&BodySpec {
        template: t,
        material: m,
        position: Vec3::new(x, y, r + 0.001),
        orientation: Quat::identity(),
        velocity: Vec3::zeros(),
        omega: Vec3::zeros(),
    });
    for _ in 0..40_000 {
        w.step();
    }
    let (load, _) = w.kinematic_load(w.walls()[f].body);
    (load, w.body_state_at(0).position.z, w.stats().wall_contacts)
}

#[test]
fn sphere_and_clump_on_a_fine_mesh_feel_the_same_force_as_on_a_plane() {
    let plane = || WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() };
    // Triangles of 2.5 mm legs under spheres of 12.5–13.75 mm radius: every sphere overlaps the
    // reach of dozens of triangles, edges and vertices.
    let mesh = Arc::new(TriMesh::grid_rectangle([-0.1, -0.1], [0.1, 0.1], 0.0, 80, 80));
    for clump in [false, true] {
        // Over a face, on an edge, on a vertex.
        for (x, y) in [(0.00071, 0.00113), (0.0025, 0.0011), (0.0025, 0.0025)] {
            let (lp, zp, np) = rest_on(plane(), clump, x, y);
            let (lm, zm, nm) = rest_on(WallShape::Mesh(mesh.clone()), clump, x, y);
            assert_eq!(np, nm, "contact count differs (clump {clump}, at {x},{y})");
            assert!(
                (lm - lp).norm() <= 1e-6 * lp.norm(),
                "load on mesh {lm} vs plane {lp} (clump {clump}, at {x},{y})"
            );
            assert!((zm - zp).abs() < 1e-9, "height {zm} vs {zp}");
        }
    }
}

fn ascii_stl() -> String {
    "solid two\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 100 0 0\n   vertex 100 100 0\n  endloop\n endfacet\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 100 100 0\n   vertex 0 100 0\n  endloop\n endfacet\nendsolid two\n".into()
}

#[test]
fn stl_meshes_read_from_ascii_and_binary() {
    let dir = std::env::temp_dir().join(format!("canetwin-stl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let a = dir.join("plate_ascii.stl");
    std::fs::write(&a, ascii_stl()).unwrap();
    let ma = TriMesh::from_stl(&a, 0.001).unwrap();
    assert_eq!(ma.len(), 2);
    assert!(ma.vertices.iter().any(|v| (v - Vec3::new(0.1, 0.1, 0.0)).norm() < 1e-9));
    // Binary, through stl_io's writer.
    let b = dir.join("plate_bin.stl");
    let tris = [
        stl_io::Triangle {
            normal: stl_io::Normal::new([0.0, 0.0, 1.0]),
            vertices: [
                stl_io::Vertex::new([0.0, 0.0, 0.0]),
                stl_io::Vertex::new([100.0, 0.0, 0.0]),
                stl_io::Vertex::new([100.0, 100.0, 0.0]),
            ],
        },
        stl_io::Triangle {
            normal: stl_io::Normal::new([0.0, 0.0, 1.0]),
            vertices: [
                stl_io::Vertex::new([0.0, 0.0, 0.0]),
                stl_io::Vertex::new([100.0, 100.0, 0.0]),
                stl_io::Vertex::new([0.0, 100.0, 0.0]),
            ],
        },
    ];
    let mut f = std::fs::File::create(&b).unwrap();
    stl_io::write_stl(&mut f, tris.iter()).unwrap();
    drop(f);
    let mb = TriMesh::from_stl(&b, 0.001).unwrap();
    assert_eq!(mb.len(), 2);
    // A sphere resting on either sees one contact.
    let mut out = Vec::new();
    mb.sphere_contacts(&Vec3::new(0.05, 0.05, 0.009), 0.01, &mut Vec::new(), &mut out);
    assert_eq!(out.len(), 1);
    // Garbage and missing files are errors, not panics.
    let g = dir.join("garbage.stl");
    std::fs::write(&g, "this is not an stl file at all").unwrap();
    assert!(TriMesh::from_stl(&g, 1.0).is_err());
    let e = TriMesh::from_stl(&dir.join("missing.stl"), 1.0).unwrap_err().to_string();
    assert!(e.contains("missing.stl"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// An externally driven plate lifts a sphere at constant speed: the plate receives the sphere's weight
/// (force and the torque about the plate's reference point), and the sphere rides along.
#[test]
fn externally_driven_plate_receives_the_load() {
    let (mats, m) = table();
    let mut p = SimParams::new(2e-5);
    p.gravity_mps2 = [0.0, 0.0, -9.81];
    let mut w = DemWorld::new(p, mats);
    let k = w.add_kinematic(KinematicBody::new("lift", Motion::External));
    w.add_wall(Wall {
        name: "plate".into(),
        shape: WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() },
        material: m,
        body: k,
    });
    sphere_at_rest(&mut w, m, Vec3::new(0.1, 0.0, 0.0126));
    let v = 0.05;
    for _ in 0..50_000 {
        let t_next = w.time() + w.params.time_step_s;
        w.set_kinematic_state(
            k,
            Vec3::new(0.0, 0.0, v * t_next),
            Quat::identity(),
            Vec3::new(0.0, 0.0, v),
            Vec3::zeros(),
        );
        w.step();
    }
    // The load is the last step's, about the plate's pose in that step: moving the plate for the
    // next step before asking must not change it (the moment arm would become −0.4 m).
    w.set_kinematic_state(k, Vec3::new(0.5, 0.0, 1.0), Quat::identity(), Vec3::zeros(), Vec3::zeros());
    let (f, tq) = w.kinematic_load(k);
    let weight = w.body_state_at(0).mass * 9.81;
    assert!((-f.z / weight - 1.0).abs() < 1e-3, "load {f} vs weight {weight}");
    // Moment about the plate's reference point (origin + lift): (0.1, 0, 0) × (0, 0, −W) = (0, W·0.1, 0).
    assert!((tq.y / (0.1 * weight) - 1.0).abs() < 1e-3, "torque {tq}");
    assert!((w.body_state_at(0).velocity.z - v).abs() < 1e-3);
}

struct Log {
    inserted: Vec<u64>,
    removed: Vec<u64>,
}

impl Observer for Log {
    fn bodies_inserted(&mut self, _t: f64, ids: &[u64]) {
        self.inserted.extend_from_slice(ids);
    }
    fn bodies_removed(&mut self, _t: f64, removed: &[BodyState]) {
        self.removed.extend(removed.iter().map(|s| s.id));
    }
}

fn factory_world(seed: u64) -> (DemWorld, Log) {
    let (mats, m) = table();
    let mut p = SimParams::new(4e-5);
    // Bodies that fall below z = −0.2 m leave.
    p.domain = Some(Aabb::new(Vec3::new(-1.0, -1.0, -0.2), Vec3::new(1.0, 1.0, 1.0)));
    let mut w = DemWorld::new(p, mats);
    // A floor with a hole: half-plane walls would need meshes; a small floor plate mesh suffices.
    let mesh = Arc::new(TriMesh::grid_rectangle([-0.15, -0.15], [0.0, 0.15], 0.0, 6, 6));
    w.add_fixed_wall("half floor", WallShape::Mesh(mesh), m);
    let f = ParticleFactory::new(
        ShapeSpec::Row { spheres: 3, length_m: 0.05 },
        TruncatedNormal { mean: 0.0275, sd: 0.00125, min: 0.025, max: 0.030 },
        244.67,
        m,
        Aabb::new(Vec3::new(-0.15, -0.15, 0.05), Vec3::new(0.15, 0.15, 0.3)),
        60.0,
        40,
        seed,
    );
    w.add_factory(f);
    (w, Log { inserted: Vec::new(), removed: Vec::new() })
}

#[test]
fn factory_inserts_at_rate_without_overlap_and_removal_takes_what_leaves() {
    let (mut w, mut log) = factory_world(3);
    let mut inserted_at_half_second = 0;
    let mut worst_overlap_at_insertion: f64 = 0.0;
    for step in 0..30_000 {
        let before = log.inserted.len();
        w.step_with(&mut log);
        if log.inserted.len() > before {
            // Right after insertion no new sphere overlaps another body (checked geometrically).
            let first_new = w.body_count() - (log.inserted.len() - before);
            let s: Vec<(Vec3, f64, usize)> = w.spheres().collect();
            for a in 0..s.len() {
                for b in a + 1..s.len() {
                    if s[a].2 != s[b].2 && s[b].2 >= first_new {
                        worst_overlap_at_insertion =
                            worst_overlap_at_insertion.max(s[a].1 + s[b].1 - (s[a].0 - s[b].0).norm());
                    }
                }
            }
        }
        if step == 12_500 {
            inserted_at_half_second = log.inserted.len();
        }
    }
    // 60 per second: 30 or 31 by t = 0.5 s, all 40 by 1.2 s.
    assert!((30..=31).contains(&inserted_at_half_second), "{inserted_at_half_second}");
    assert_eq!(log.inserted.len(), 40);
    assert!(worst_overlap_at_insertion <= 0.0, "overlap at insertion {worst_overlap_at_insertion}");
    // Billets that missed the half floor fell out of the domain and were removed.
    assert!(!log.removed.is_empty());
    assert_eq!(w.body_count() + log.removed.len(), 40);
    assert!(w.spheres().all(|(p, _, _)| p.z > -0.2));
    // Same seed → same result; another seed → another.
    let (mut w2, mut l2) = factory_world(3);
    let (mut w3, mut l3) = factory_world(4);
    for _ in 0..30_000 {
        w2.step_with(&mut l2);
        w3.step_with(&mut l3);
    }
    assert_eq!(w2.state_hash(), w.state_hash());
    assert_ne!(w3.state_hash(), w.state_hash());
}

/// A sphere set on a turntable (a plane rotating about z) is dragged by friction until its contact
/// point moves with the table: the contact must use the wall's velocity ω × r at the contact point
/// (a wall velocity taken at the table's reference point, zero here, would never drag it).
#[test]
fn rotating_wall_drags_a_sphere_by_its_surface_velocity() {
    let (mats, m) = table();
    let mut w = DemWorld::new(SimParams::new(2e-5), mats);
    let k = w.add_kinematic(KinematicBody::new(
        "turntable",
        Motion::Rotation { axis_point_m: [0.0, 0.0, 0.0], axis: [0.0, 0.0, 1.0], omega_radps: 2.0 },
    ));
    w.add_wall(Wall {
        name: "table".into(),
        shape: WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() },
        material: m,
        body: k,
    });
    sphere_at_rest(&mut w, m, Vec3::new(0.2, 0.0, 0.0125));
    for _ in 0..20_000 {
        w.step();
    }
    let s = w.body_state_at(0);
    let contact = s.position - Vec3::new(0.0, 0.0, 0.0125);
    let v_sphere = s.velocity + s.omega.cross(&(contact - s.position));
    let v_table = Vec3::new(0.0, 0.0, 2.0).cross(&contact);
    assert!(s.velocity.norm() > 0.05, "not dragged: {}", s.velocity);
    assert!((v_sphere - v_table).norm() < 1e-3 * v_table.norm() + 1e-4, "slip {}", (v_sphere - v_table).norm());
}

/// A sphere rests inside a horizontal cylinder (inside wall) at its bottom, and on top of another
/// (outside wall): the walls carry its weight.
#[test]
fn cylinders_hold_spheres_inside_and_outside() {
    for inside in [true, false] {
        let (mats, m) = table();
        let mut w = DemWorld::new(SimParams::new(2e-5), mats);
        let c = w.add_fixed_wall(
            "drum",
            WallShape::Cylinder {
                point: Vec3::zeros(),
                axis: Vec3::x(),
                radius: 0.1,
                inside,
                extent: Some([-0.2, 0.2]),
            },
            m,
        );
        let t = w.add_template(ClumpTemplate::sphere(0.0125, 244.67));
        let z = if inside { -0.1 + 0.0126 } else { 0.1 + 0.0126 };
        w.add_body(&BodySpec {
            template: t,
            material: m,
            position: Vec3::new(0.0, 0.0, z),
            orientation: Quat::identity(),
            velocity: Vec3::zeros(),
            omega: Vec3::zeros(),
        });
        for _ in 0..30_000 {
            w.step();
        }
        let (f, _) = w.kinematic_load(w.walls()[c].body);
        let weight = w.body_state_at(0).mass * 9.81;
        assert!((-f.z / weight - 1.0).abs() < 1e-3, "inside {inside}: {f} vs {weight}");
        assert!(w.body_state_at(0).position.y.abs() < 1e-9);
    }
}

/// Type C (epsd) rolling resistance: once the rolling spring is at its cap μr R* F_n, a sphere on a
/// plane decelerates as under type A: a = −(5/7) μr g.
#[test]
fn epsd_rolling_resistance_at_its_cap_decelerates_like_type_a() {
    let mu_r = 0.05;
    let mut mats = MaterialTable::new();
    let m = mats.add(Material::from_youngs(1e8, 0.3, 1000.0));
    mats.set_pair(m, m, PairParams { restitution: 0.5, static_friction: 0.8, rolling_friction: mu_r });
    let mut p = SimParams::new(2e-6);
    p.contact.rolling = RollingModel::Epsd { damping_ratio: 0.3 };
    let mut w = DemWorld::new(p, mats);
    w.add_fixed_wall("floor", WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() }, m);
    let t = w.add_template(ClumpTemplate::sphere(0.01, 1000.0));
    w.add_body(&BodySpec {
        template: t,
        material: m,
        position: Vec3::new(0.0, 0.0, 0.00999),
        orientation: Quat::identity(),
        velocity: Vec3::zeros(),
        omega: Vec3::zeros(),
    });
    for _ in 0..20_000 {
        w.step();
    }
    w.set_body_velocity(0, Vec3::new(0.5, 0.0, 0.0), Vec3::new(0.0, 50.0, 0.0));
    for _ in 0..5_000 {
        w.step();
    }
    let (t0, v0) = (w.time(), w.body_state_at(0).velocity.x);
    for _ in 0..50_000 {
        w.step();
    }
    let a = (w.body_state_at(0).velocity.x - v0) / (w.time() - t0);
    let expect = -5.0 / 7.0 * mu_r * 9.81;
    assert!((a / expect - 1.0).abs() < 0.02, "a = {a}, expected {expect}");
}

/// Type C (epsd) rolling resistance in a bed: a part of the contact phase with more wall contacts
/// than a batch has lanes (the box600 bed on its floor: 100 and more) carries every wall contact's
/// rolling history through the batches (it once indexed the batch's lane histories by the contact's
/// place in the list and panicked at the 33rd), and one and two threads give the same bits.
#[test]
fn epsd_rolling_resistance_runs_a_bed_with_many_wall_contacts_the_same_at_any_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut w = canetwin_dem::bench::BenchCase::Box600.build(1);
            w.params.contact.rolling = RollingModel::Epsd { damping_ratio: 0.3 };
            w.set_adaptive_threads(false);
            let mut most = 0;
            for _ in 0..3_000 {
                w.step();
                most = most.max(w.stats().wall_contacts);
            }
            assert!(most > 64, "only {most} wall contacts");
            w.state_hash()
        })
    };
    assert_eq!(run(2), run(1));
}
