//! The fill-related model extensions of the diagnosis catalogue in the DEM seed meter: a defective rake
//! bar, chain vibration and chordal action, box vibration, billet shape and material parameters; and the
//! baseline unchanged (bitwise) when they are off or neutral.

use canetwin_dem::boundary::WallShape;
use canetwin_dem::config::Source;
use canetwin_dem::factory::{ParticleFactory, ShapeSpec};
use canetwin_dem::math::{Aabb, PI, Real, Vec3};
use canetwin_dem::prelude::ClumpTemplate;
use canetwin_meter::chain::{ChainSource, ChainState, ChordalChain, UniformChain};
use canetwin_meter::config::{ScenarioConfig, SeedFillingConfig, StlDevice};
use canetwin_meter::extensions::{
    BilletShape, BoxVibration, ChainVibration, DefectiveRakeBar, Extensions, MaterialParameters,
};
use canetwin_meter::filling::{NoHooks, SeedFilling, build_device, chain_source};

/// Highest z (m) of the wall called `name` in its owner's frame: a mesh's top vertex, or the top face of
/// an axis-aligned cuboid.
fn mesh_top(world: &canetwin_dem::DemWorld, name: &str) -> Real {
    let w = world.walls().iter().find(|w| w.name == name).unwrap_or_else(|| panic!("no wall {name}"));
    match &w.shape {
        WallShape::Mesh(m) => m.vertices.iter().map(|v| v.z).fold(Real::NEG_INFINITY, Real::max),
        WallShape::Cuboid { centre, orientation, half_extents } => {
            assert_eq!(orientation.angle(), 0.0, "{name}: a default rake bar is axis-aligned");
            centre.z + half_extents.z
        }
        _ => panic!("{name} is neither a mesh nor a cuboid"),
    }
}

#[test]
fn the_defective_bar_is_lower_and_the_others_are_not() {
    let mut cfg = SeedFillingConfig::default();
    cfg.extensions.defective_rake_bar = Some(DefectiveRakeBar { bar_index: 7, height_loss_m: 0.012 });
    let (world, device, _, _) = build_device(&cfg).unwrap();
    for i in 0..device.bars.len() {
        let top = mesh_top(&world, &format!("rake bar {i}"));
        let want = if i == 7 { 0.035 - 0.012 } else { 0.035 };
        assert!((top - want).abs() < 1e-15, "bar {i}: {top}");
    }
    // An STL rake bar (mm, 40 mm high) is scaled along its normal by (35 − 12) / 35.
    let dir = std::env::temp_dir().join(format!("canetwin-ext-bar-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (box_path, bar_path) = (dir.join("box.stl"), dir.join("bar.stl"));
    std::fs::write(&box_path, stl_cuboid([-180.0, 90.0, -1.0], [180.0, 390.0, 0.0])).unwrap();
    std::fs::write(&bar_path, stl_cuboid([-60.0, -10.0, 0.0], [60.0, 0.0, 40.0])).unwrap();
    cfg.stl = Some(StlDevice { seed_box: box_path, chain_plate: None, rake_bar: Some(bar_path), scale: 0.001 });
    let (world, _, _, _) = build_device(&cfg).unwrap();
    assert!((mesh_top(&world, "rake bar 7") - 0.040 * 23.0 / 35.0).abs() < 1e-9);
    assert!((mesh_top(&world, "rake bar 6") - 0.040).abs() < 1e-9);
    std::fs::remove_dir_all(&dir).ok();
}

/// An ASCII STL of an axis-aligned box (corners in the file's units).
fn stl_cuboid(lo: [Real; 3], hi: [Real; 3]) -> String {
    let m = canetwin_dem::boundary::TriMesh::cuboid(Vec3::from(lo), Vec3::from(hi)).unwrap();
    let mut s = String::from("solid c\n");
    for t in &m.triangles {
        s.push_str("facet normal 0 0 0\n outer loop\n");
        for &k in t {
            let v = m.vertices[k as usize];
            s.push_str(&format!("  vertex {} {} {}\n", v.x, v.y, v.z));
        }
        s.push_str(" endloop\nendfacet\n");
    }
    s.push_str("endsolid c\n");
    s
}

#[test]
fn the_vibrated_chain_state_follows_the_formula_and_drives_the_device() {
    let (a, f) = (0.0015, 20.0);
    let st = ChainState { travel_m: 0.3, speed_mps: 0.848 };
    let w = 2.0 * PI * f;
    for t in [0.0, 0.0125, 0.025, 0.031, 1.234] {
        let v = st.vibrated(a, f, t);
        assert!((v.travel_m - (0.3 + a * (w * t).sin())).abs() < 1e-15, "{t}");
        assert!((v.speed_mps - (0.848 + a * w * (w * t).cos())).abs() < 1e-13, "{t}");
    }
    // A quarter period: the full amplitude, no added speed; t = 0: the peak speed A·2πf.
    let q = st.vibrated(a, f, 0.25 / f);
    assert!((q.travel_m - 0.3015).abs() < 1e-15 && (q.speed_mps - 0.848).abs() < 1e-13);
    assert!((st.vibrated(a, f, 0.0).speed_mps - (0.848 + a * w)).abs() < 1e-13);
    // In a run the bars and the counter take the vibrated state at the step's end time.
    let mut cfg = SeedFillingConfig::default();
    cfg.billets.count = 0;
    cfg.extensions.chain_vibration = Some(ChainVibration { chordal_action: false, amplitude_m: a, frequency_hz: f });
    let mut run = SeedFilling::new(&cfg).unwrap();
    let dt = run.world.params.time_step_s;
    let mut src = UniformChain { speed_mps: 0.848, start_s: 0.0 };
    for k in 1..=200u32 {
        let t = Real::from(k) * dt;
        let s = src.state_at(t);
        run.step(s, &mut NoHooks);
        let want = s.vibrated(a, f, run.world.time());
        assert_eq!(run.chain_state(), want);
        let bar = &run.world.kinematic_bodies()[run.device.bars[3]];
        let frame = run.device.bar_frame(3, want.travel_m);
        assert!((bar.position - frame.point).norm() < 1e-15);
        assert!((bar.velocity - frame.tangent * want.speed_mps).norm() < 1e-12);
    }
    // A bar held 1 mm short of the counting line by the source swings across it ±1.5 mm every period:
    // it is counted once, when it first crosses.
    let mut run = SeedFilling::new(&cfg).unwrap();
    let travel = run.device.counting_s_m - 0.001 - run.device.bar_arc_m(0, 0.0);
    run.jump_chain(ChainState { travel_m: travel - 0.05, speed_mps: 0.0 });
    run.jump_chain(ChainState { travel_m: travel, speed_mps: 0.0 });
    let mut hooks = Collect(Vec::new());
    for _ in 0..(5.0 / f / run.world.params.time_step_s) as u32 {
        run.step(ChainState { travel_m: travel, speed_mps: 0.0 }, &mut hooks);
    }
    assert_eq!(hooks.0.len(), 1, "{:?}", hooks.0);
    assert_eq!(hooks.0[0].bar_index, 0);
}

struct Collect(Vec<canetwin_meter::FillEvent>);
impl canetwin_meter::FillHooks for Collect {
    fn fill(&mut self, e: &canetwin_meter::FillEvent) {
        self.0.push(*e);
    }
}

#[test]
fn chordal_action_has_the_mean_speed_the_ripple_and_a_continuous_travel() {
    let c = ChordalChain { speed_mps: 0.848, start_s: 4.0, pitch_m: 0.0508, teeth: 11 };
    let mut src = c;
    let at = |t: Real| {
        let mut s = c;
        s.state_at(t)
    };
    let z = 11.0;
    let rp = c.pitch_radius_m();
    assert!((rp - 0.0508 / (2.0 * (PI / z).sin())).abs() < 1e-15);
    // At rest until the start, and moving off from zero travel.
    assert_eq!(src.state_at(3.0), ChainState::default());
    assert_eq!(src.state_at(4.0), ChainState::default());
    assert!(src.state_at(4.0 + 1e-9).travel_m.abs() < 1e-9);
    // One tooth takes p / v: over it the chain moves one pitch (mean speed v), and the integral of the
    // speed is the travel.
    let tooth_s = c.pitch_m / c.speed_mps;
    let n = 20_000;
    let (mut integral, mut vmin, mut vmax) = (0.0, Real::INFINITY, 0.0 as Real);
    let t0 = 4.0 + 3.0 * tooth_s;
    let x0 = at(t0 + 1e-12).travel_m;
    for k in 0..n {
        let t = t0 + (k as Real + 0.5) / n as Real * tooth_s;
        let v = src.state_at(t).speed_mps;
        integral += v * tooth_s / n as Real;
        vmin = vmin.min(v);
        vmax = vmax.max(v);
    }
    let x1 = src.state_at(t0 + tooth_s - 1e-12).travel_m;
    assert!((x1 - x0 - c.pitch_m).abs() < 1e-9, "{}", x1 - x0);
    assert!((integral - c.pitch_m).abs() < 1e-8, "{integral}");
    assert!((integral / tooth_s - c.speed_mps).abs() < 1e-6);
    assert!((x0 - 3.0 * c.pitch_m).abs() < 1e-9, "three teeth: three pitches ({x0})");
    // Speed ripple: ω R_p between cos(π/z) and 1.
    let w = c.omega_radps();
    assert!((w - 2.0 * PI * 0.848 / (11.0 * 0.0508)).abs() < 1e-12);
    assert!((vmax - w * rp).abs() < 1e-6 && ((vmax - vmin) / vmax - (1.0 - (PI / z).cos())).abs() < 1e-5);
    // Continuity across tooth boundaries, and the speed is the derivative of the travel.
    for k in 1..6 {
        let tb = 4.0 + k as Real * tooth_s;
        let (a, b) = (src.state_at(tb - 1e-9), src.state_at(tb + 1e-9));
        assert!((b.travel_m - a.travel_m).abs() < 1e-8, "tooth {k}: {} {}", a.travel_m, b.travel_m);
        assert!((a.travel_m - k as Real * c.pitch_m).abs() < 1e-8);
        let h = 1e-6;
        let tm = tb + 0.3 * tooth_s;
        let d = (src.state_at(tm + h).travel_m - src.state_at(tm - h).travel_m) / (2.0 * h);
        assert!((d - src.state_at(tm).speed_mps).abs() < 1e-6);
    }
    // `fill`'s source: chordal with the extension, the uniform chain without.
    let mut cfg = SeedFillingConfig::default();
    let t = 4.0 + 0.37 * tooth_s;
    assert_eq!(chain_source(&cfg).state_at(t), UniformChain { speed_mps: 0.848, start_s: 4.0 }.state_at(t));
    cfg.extensions.chain_vibration = Some(ChainVibration { chordal_action: true, ..Default::default() });
    assert_eq!(chain_source(&cfg).state_at(t), at(t));
}

#[test]
fn the_box_walls_vibrate_on_one_body_and_the_chain_does_not() {
    let (a, f) = (0.002, 25.0);
    let mut cfg = SeedFillingConfig::default();
    cfg.billets.count = 10;
    cfg.extensions.box_vibration = Some(BoxVibration { amplitude_m: a, frequency_hz: f });
    let mut run = SeedFilling::new(&cfg).unwrap();
    let body = run.device.box_body.expect("a box body");
    let on_box: Vec<&str> = run.world.walls().iter().filter(|w| w.body == body).map(|w| w.name.as_str()).collect();
    for name in ["box side -x", "box side +x", "box back", "floor back slope", "floor side +x", "floor side -x"] {
        assert!(on_box.contains(&name), "{name} not on the box body: {on_box:?}");
    }
    assert!(on_box.contains(&"chain plate +x") && on_box.contains(&"chain plate -x"));
    assert!(!on_box.iter().any(|n| n.starts_with("rake bar") || n.contains("sprocket") || *n == "chain"));
    let region = run.device.insertion_region();
    let w = 2.0 * PI * f;
    for _ in 0..1000 {
        run.step(ChainState::default(), &mut NoHooks);
        let t = run.world.time();
        let k = &run.world.kinematic_bodies()[body];
        assert!((k.position - Vec3::new(0.0, 0.0, a * (w * t).sin())).norm() < 1e-12, "{t}");
        assert!((k.velocity - Vec3::new(0.0, 0.0, a * w * (w * t).cos())).norm() < 1e-9, "{t}");
    }
    // The insertion region stays where it was, and the billets stay in the box.
    assert_eq!(run.device.insertion_region(), region);
    assert!(run.world.body_count() > 0);
    // Without the extension every wall is fixed on its own body.
    let base = SeedFilling::new(&SeedFillingConfig::default()).unwrap();
    assert!(base.device.box_body.is_none());
}

#[test]
fn bent_billets_have_the_bend_and_the_share() {
    // The template: the two halves' axes meet at the bend.
    for bend in [10.0, 15.0, 20.0, 45.0] {
        let t = ClumpTemplate::bent_row(3, 0.0275, 0.05, bend, 244.67, 32);
        let (c0, c1, c2) = (t.offsets[0], t.offsets[1], t.offsets[2]);
        let angle = (c2 - c1).angle(&(c1 - c0)).to_degrees();
        assert!((angle - bend).abs() < 1e-9, "{angle} vs {bend}");
        assert!(((c2 - c1).norm() - 0.01125).abs() < 1e-12 && ((c1 - c0).norm() - 0.01125).abs() < 1e-12);
    }
    // The config's shape: a mix, a share `bent_fraction` bent, drawn by the factory's seeded stream.
    let mut cfg = SeedFillingConfig::default();
    cfg.extensions.billet_shape = Some(BilletShape { bent_fraction: 0.2, bend_deg: 15.0, ..Default::default() });
    let shape = cfg.billet_shape();
    shape.validate().unwrap();
    let factory = |seed| {
        ParticleFactory::new(
            shape.clone(),
            cfg.billets.diameter(),
            244.67,
            0,
            Aabb::new(Vec3::zeros(), Vec3::repeat(1.0)),
            1.0,
            2000,
            seed,
        )
    };
    let (mut f1, mut f2) = (factory(5), factory(5));
    let n = 2000;
    let mut bent = 0;
    for _ in 0..n {
        let (s, d) = f1.sample_shape();
        assert_eq!((s.clone(), d), f2.sample_shape(), "deterministic");
        match s {
            ShapeSpec::BentRow { spheres: 3, length_m, bend_deg } => {
                assert_eq!((length_m, bend_deg), (0.05, 15.0));
                bent += 1;
            }
            ShapeSpec::Row { spheres: 3, length_m } => assert_eq!(length_m, 0.05),
            other => panic!("{other:?}"),
        }
        assert!((0.025..=0.030).contains(&d));
    }
    let (p, nn) = (0.2, n as Real);
    let sigma = (nn * p * (1.0 - p)).sqrt();
    assert!((bent as Real - nn * p).abs() <= 3.0 * sigma, "{bent} bent of {n}");
    // Without bent billets the shape is the plain row (no draw for the shape: the baseline's stream).
    cfg.extensions.billet_shape = Some(BilletShape { length_m: 0.06, ..Default::default() });
    assert_eq!(cfg.billet_shape(), ShapeSpec::Row { spheres: 3, length_m: 0.06 });
}

#[test]
fn billet_shape_overrides_length_and_diameter_and_widens_the_bounds() {
    let mut cfg = SeedFillingConfig::default();
    cfg.extensions.billet_shape = Some(BilletShape { length_m: 0.06, diameter_mean_m: 0.0285, ..Default::default() });
    let b = cfg.effective_billets();
    assert_eq!((b.length_m, b.diameter_mean_m, b.diameter_min_m, b.diameter_max_m), (0.06, 0.0285, 0.025, 0.030));
    // 3.2 mm: outside [25, 30] mm, both bounds move out by the shift of 4.5 mm.
    cfg.extensions.billet_shape = Some(BilletShape { diameter_mean_m: 0.032, ..Default::default() });
    let b = cfg.effective_billets();
    assert!((b.diameter_min_m - 0.0205).abs() < 1e-15 && (b.diameter_max_m - 0.0345).abs() < 1e-15);
    // The smaller smallest sphere shortens the time step (Rayleigh time ∝ radius).
    let base = SeedFillingConfig::default().time_step_s();
    assert!((cfg.time_step_s() / base - 0.0205 / 0.025).abs() < 1e-12);
    // A billet shorter than its largest sphere is refused, naming the overlay's key.
    let src = Source::from_text("o.toml", "[billet_shape]\nlength_m = 0.02\n");
    let o = Extensions::from_source(&src).unwrap();
    let e = SeedFillingConfig::default().with_overlay(&o, &src).unwrap_err().to_string();
    assert!(e.contains("o.toml:2") && e.contains("billet_shape.length_m"), "{e}");
}

#[test]
fn material_factors_reach_the_material_table() {
    let mut cfg = SeedFillingConfig::default();
    cfg.billets.count = 3;
    cfg.extensions.material_parameters = Some(MaterialParameters {
        billet_billet_friction_factor: 1.3,
        billet_steel_friction_factor: 0.7,
        rolling_friction_factor: 2.0,
        restitution_factor: 0.5,
        billet_density_kg_m3: 1100.0,
    });
    let (world, _, _, ids) = build_device(&cfg).unwrap();
    let t = &world.materials;
    let bb = t.pair(ids.billet, ids.billet).unwrap();
    let bs = t.pair(ids.billet, ids.steel).unwrap();
    assert!((bb.static_friction - 0.352 * 1.3).abs() < 1e-15 && (bs.static_friction - 0.377 * 0.7).abs() < 1e-15);
    assert!((bb.rolling_friction - 0.052).abs() < 1e-15 && (bs.rolling_friction - 0.078).abs() < 1e-15);
    assert!((bb.restitution - 0.334).abs() < 1e-15 && (bs.restitution - 0.286).abs() < 1e-15);
    assert_eq!(t.material(ids.billet).density_kg_m3, 1100.0);
    assert_eq!(t.constants(ids.billet, ids.billet).mu_s, bb.static_friction);
    // The denser billet: a longer Rayleigh time step (∝ √ρ), and heavier generated billets.
    let base = SeedFillingConfig::default().time_step_s();
    assert!((cfg.time_step_s() / base - (1100.0_f64 / 244.67).sqrt()).abs() < 1e-12);
    let mut run = SeedFilling::new(&cfg).unwrap();
    assert_eq!(run.world.params.time_step_s, cfg.time_step_s());
    run.step(ChainState::default(), &mut NoHooks);
    let s = run.world.body_state_at(0);
    let tpl = run.world.template(s.template);
    assert!((s.mass / tpl.mass_kg - 1.0).abs() < 1e-12);
    let r = tpl.radii[0];
    // Three overlapping spheres of radius r: between one and three solid spheres of 1100 kg/m³.
    let one = 1100.0 * 4.0 / 3.0 * PI * r * r * r;
    assert!(s.mass > one && s.mass < 3.0 * one, "{} vs {one}", s.mass);
    // The restitution factor may not take a coefficient to 1: 0.668 × 1.5 = 1.002.
    let src = Source::from_text("o.toml", "[material_parameters]\nrestitution_factor = 1.5\n");
    let o = Extensions::from_source(&src).unwrap();
    let e = SeedFillingConfig::default().with_overlay(&o, &src).unwrap_err().to_string();
    assert!(e.contains("o.toml:2") && e.contains("material_parameters.restitution_factor"), "{e}");
    let src = Source::from_text("o.toml", "[material_parameters]\nrestitution_factor = 1.4\n");
    let o = Extensions::from_source(&src).unwrap();
    assert!(SeedFillingConfig::default().with_overlay(&o, &src).is_ok());
}

/// A fingerprint of a short run with the chain moving (from 0.1 s): every billet's final position and
/// velocity, the bars' load every 100 steps, the fill events.
fn fingerprint(cfg: &SeedFillingConfig) -> Vec<u64> {
    let mut run = SeedFilling::new(cfg).unwrap();
    let mut src = chain_source(cfg);
    let dt = run.world.params.time_step_s;
    let steps = (cfg.simulation.end_time_s / dt).round() as u64;
    let mut out = Vec::new();
    for k in 0..steps {
        let st = src.state_at((k + 1) as Real * dt);
        run.step(st, &mut NoHooks);
        if k % 100 == 0 {
            out.push(run.bar_force_n().to_bits());
        }
    }
    for k in 0..run.world.body_count() {
        let s = run.world.body_state_at(k);
        out.extend(s.position.iter().chain(s.velocity.iter()).map(|x| x.to_bits()));
    }
    let o = run.finish();
    out.extend(o.events.iter().flat_map(|e| [e.t_s.to_bits(), u64::from(e.count), u64::from(e.bar_index)]));
    out
}

fn short_config() -> SeedFillingConfig {
    let text = "[billets]\ncount = 60\nrate_per_s = 600.0\n[chain]\nstart_s = 0.1\n[simulation]\nend_time_s = 0.6\n";
    SeedFillingConfig::from_source(Source::from_text("short.toml", text)).unwrap().config
}

#[test]
fn neutral_extensions_leave_the_baseline_bitwise_unchanged() {
    let base = short_config();
    assert!(base.extensions.is_empty());
    let a = fingerprint(&base);
    // The same configuration with an empty [extensions] table, and with every fill-related mechanism
    // present at its neutral setting: the same run to the bit.
    let text = "[billets]\ncount = 60\nrate_per_s = 600.0\n[chain]\nstart_s = 0.1\n[simulation]\nend_time_s = 0.6\n[extensions]\n";
    let empty = SeedFillingConfig::from_source(Source::from_text("short.toml", text)).unwrap().config;
    assert_eq!(empty, base);
    let mut neutral = base.clone();
    neutral.extensions = Extensions {
        chain_vibration: Some(ChainVibration::default()),
        defective_rake_bar: Some(DefectiveRakeBar { bar_index: 2, height_loss_m: 0.0 }),
        billet_shape: Some(BilletShape::default()),
        material_parameters: Some(MaterialParameters::default()),
        ..Default::default()
    };
    assert_eq!(fingerprint(&neutral), a);
    // And an active mechanism does change it.
    let mut on = base.clone();
    on.extensions.defective_rake_bar = Some(DefectiveRakeBar { bar_index: 9, height_loss_m: 0.02 });
    on.extensions.material_parameters =
        Some(MaterialParameters { billet_steel_friction_factor: 1.3, ..Default::default() });
    assert_ne!(fingerprint(&on), a);
}
