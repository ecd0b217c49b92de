//! Scenario configuration (TOML, `deny_unknown_fields`, every default documented): the seed-filling
//! run (`config/seed_filling.toml`) and the angle-of-repose test (`config/angle_of_repose.toml`).
//! Defaults are the paper's (Wang et al. 2022, Table 1 and section 2) and `spec/seed-meter.md`'s.

use canetwin_dem::SimParams;
use canetwin_dem::config::{ConfigError, Source};
use canetwin_dem::factory::{ShapePart, ShapeSpec, TruncatedNormal};
use canetwin_dem::material::{ContactOptions, Material, PairParams, RollingModel, rayleigh_time_s};
use canetwin_dem::math::Aabb;
use canetwin_dem::math::Real;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The embedded default seed-filling configuration (the same text as `config/seed_filling.toml`).
pub const DEFAULT_SEED_FILLING: &str = include_str!("../../../config/seed_filling.toml");
/// The embedded default angle-of-repose configuration (`config/angle_of_repose.toml`).
pub const DEFAULT_ANGLE_OF_REPOSE: &str = include_str!("../../../config/angle_of_repose.toml");

/// `[simulation]`: time step and duration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Simulation {
    /// Time step (s); 0 (default) = `time_step_fraction` × the Rayleigh time of the smallest billet
    /// sphere (40 µs at the defaults).
    pub time_step_s: Real,
    /// Fraction of the Rayleigh time used when `time_step_s` is 0; default 0.20 (the paper's).
    pub time_step_fraction: Real,
    /// Simulated time (s); default 57.6 (the paper's).
    pub end_time_s: Real,
    /// Random seed of billet sizes, positions and orientations; default 1.
    pub seed: u64,
    /// Verlet skin (m); default 0.0075 (the benchmark's).
    pub skin_m: Real,
    /// `[simulation.contact_law]`: rolling model and normal-force clamp; default EDEM's standard
    /// constant-torque rolling friction (type A), no clamp.
    pub contact_law: ContactOptions,
}

impl Simulation {
    /// Engine parameters: time step `time_step_s` (s), this section's skin and contact law, and bodies
    /// removed when their centre leaves `domain`.
    pub fn world_params(&self, time_step_s: Real, domain: Aabb) -> SimParams {
        let mut p = SimParams::new(time_step_s);
        p.skin_m = Some(self.skin_m);
        p.contact = self.contact_law;
        p.domain = Some(domain);
        p
    }
}

impl Default for Simulation {
    fn default() -> Self {
        Self {
            time_step_s: 0.0,
            time_step_fraction: 0.20,
            end_time_s: 57.6,
            seed: 1,
            skin_m: 0.0075,
            contact_law: ContactOptions::default(),
        }
    }
}

/// `[chain]`: the rake-bar chain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Chain {
    /// Chain angle θ from the horizontal, on the box side (degrees, 90–135); default 117.
    pub angle_deg: Real,
    /// Roller-chain pitch p (m); default 0.0508.
    pub pitch_m: Real,
    /// Links in the loop; default 40.
    pub links: u32,
    /// Teeth of each sprocket z; default 11 (pitch radius p / (2 sin(π/z)) = 0.0902 m).
    pub sprocket_teeth: u32,
    /// Chain width across (m); default 0.12.
    pub width_m: Real,
    /// Uniform chain speed of the baseline (m/s); default 0.848 (the paper's 2πRn at 90 rpm).
    pub speed_mps: Real,
    /// Time the chain starts (s); default 4.0.
    pub start_s: Real,
    /// Rake bars on the chain, evenly spaced; default 10 (one every 4 links).
    pub rake_bars: u32,
    /// How far a bar protrudes normal to the chain surface (m); default 0.035.
    pub bar_height_m: Real,
    /// Bar thickness along the chain (m); default 0.010.
    pub bar_thickness_m: Real,
    /// Arc length of bar 0's upper face from the lower tangent point at t = 0 (m); default −0.05 (just
    /// below the box, so that every bar enters the box after the start).
    pub bar_phase_m: Real,
    /// The fixed plate beside the chain lies this far behind the chain's surface (m); default 0 (flush:
    /// a step here is a ledge that billets lodge against).
    pub plate_recess_m: Real,
    /// Whether the chain's surface between the bars moves with the chain (a conveying chain) or is a
    /// fixed slide plate over which only the bars move; default true.
    pub surface_moves: bool,
}

impl Default for Chain {
    fn default() -> Self {
        Self {
            angle_deg: 117.0,
            pitch_m: 0.0508,
            links: 40,
            sprocket_teeth: 11,
            width_m: 0.12,
            speed_mps: 0.848,
            start_s: 4.0,
            rake_bars: 10,
            bar_height_m: 0.035,
            bar_thickness_m: 0.010,
            bar_phase_m: -0.05,
            plate_recess_m: 0.0,
            surface_moves: true,
        }
    }
}

impl Chain {
    /// Sprocket pitch radius p / (2 sin(π/z)) (m).
    pub fn pitch_radius_m(&self) -> Real {
        self.pitch_m / (2.0 * (canetwin_dem::math::PI / self.sprocket_teeth as Real).sin())
    }

    /// Drive-wheel speed (rpm) the paper quotes for this chain speed: v / (2π · 0.09 m) (its 0.848 m/s
    /// at 90 rpm).
    pub fn paper_rpm(&self) -> Real {
        self.speed_mps / (2.0 * canetwin_dem::math::PI * 0.09) * 60.0
    }

    /// Sprocket centre distance (links − z) p / 2 (m).
    pub fn centre_distance_m(&self) -> Real {
        (self.links as Real - self.sprocket_teeth as Real) * self.pitch_m / 2.0
    }
}

/// `[box]`: the seed box, fixed in the world; the chain turns about its lower sprocket.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeedBox {
    /// Width across the chain, chain in the middle (m); default 0.36.
    pub width_m: Real,
    /// Depth from the chain plane at its foot (θ = 90°) to the back wall (m); default 0.30.
    pub depth_m: Real,
    /// Height above the floor's lowest point (m); default 0.35.
    pub height_m: Real,
    /// Slope of the floor from each side wall down towards the chain (degrees); default 35.
    pub floor_side_slope_deg: Real,
    /// Slope of the floor from the back wall down towards the chain (degrees); default 35. The spec's
    /// 20° is below the billet–steel friction angle (atan 0.377 = 20.7°) and the billets' angle of
    /// repose: a layer of billets stays on it, the box never empties and the runs split by seed into
    /// drained and jammed ones (see the README); 35° drains the box.
    pub floor_back_slope_deg: Real,
    /// Width of a flat trough between the two side slopes (m); default 0: the side slopes meet under
    /// the chain's centre line (a trough as wide as the chain leaves a ledge beside the bars, where
    /// billets lodge).
    pub floor_flat_width_m: Real,
    /// Build the floor as one smooth mesh (an elliptic cone from the chain foot: side slope across, back
    /// slope towards the back, no valley lines) instead of three planes; default false.
    pub floor_rounded: bool,
}

impl Default for SeedBox {
    fn default() -> Self {
        Self {
            width_m: 0.36,
            depth_m: 0.30,
            height_m: 0.35,
            floor_side_slope_deg: 35.0,
            floor_back_slope_deg: 35.0,
            floor_flat_width_m: 0.0,
            floor_rounded: false,
        }
    }
}

/// `[counting]`: the counting line and a bar's pocket (spec/seed-meter.md, Counting).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Counting {
    /// Counting line, along the chain below the upper sprocket's tangent point (m); default 0.20.
    pub line_below_top_m: Real,
    /// Pocket length ahead of the bar's upper face (m); default 0.15.
    pub pocket_length_m: Real,
    /// Pocket height above the chain surface (m); default 0.06.
    pub pocket_height_m: Real,
    /// Pocket margin beyond half the chain width on each side (m); default 0.02.
    pub pocket_side_margin_m: Real,
    /// A billet moves with the bar when its speed along the chain is within this fraction of the
    /// bar's; default 0.20.
    pub speed_tolerance: Real,
    /// The counting window ends when fewer billets than this are in the box (no feed); default 5.
    pub stop_remaining: u32,
    /// Stop the simulation when the counting window ends (saves time in sweeps); default false (the
    /// paper's full 57.6 s).
    pub stop_at_window_end: bool,
}

impl Default for Counting {
    fn default() -> Self {
        Self {
            line_below_top_m: 0.20,
            pocket_length_m: 0.15,
            pocket_height_m: 0.06,
            pocket_side_margin_m: 0.02,
            speed_tolerance: 0.20,
            stop_remaining: 5,
            stop_at_window_end: false,
        }
    }
}

/// `[billets]`: 3-sphere clumps in a row (the paper's billet model).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Billets {
    /// Billets generated; default 200.
    pub count: u32,
    /// Generation rate (billets/s); default 60.
    pub rate_per_s: Real,
    /// Spheres per billet, equal and in a row; default 3.
    pub spheres: u32,
    /// Billet length L (m): outer sphere centres at ±(L − d)/2; default 0.050.
    pub length_m: Real,
    /// Mean sphere diameter (m); default 0.0275.
    pub diameter_mean_m: Real,
    /// Standard deviation of the diameter (m); default 0.00125.
    pub diameter_sd_m: Real,
    /// Smallest diameter (m); default 0.025.
    pub diameter_min_m: Real,
    /// Largest diameter (m); default 0.030.
    pub diameter_max_m: Real,
}

impl Default for Billets {
    fn default() -> Self {
        Self {
            count: 200,
            rate_per_s: 60.0,
            spheres: 3,
            length_m: 0.050,
            diameter_mean_m: 0.0275,
            diameter_sd_m: 0.00125,
            diameter_min_m: 0.025,
            diameter_max_m: 0.030,
        }
    }
}

impl Billets {
    /// The clump shape: one sphere, or `spheres` equal spheres in a row of length `length_m`.
    pub fn shape(&self) -> ShapeSpec {
        if self.spheres == 1 {
            ShapeSpec::Sphere
        } else {
            ShapeSpec::Row { spheres: self.spheres as usize, length_m: self.length_m }
        }
    }

    /// The diameter distribution.
    pub fn diameter(&self) -> TruncatedNormal {
        TruncatedNormal {
            mean: self.diameter_mean_m,
            sd: self.diameter_sd_m,
            min: self.diameter_min_m,
            max: self.diameter_max_m,
        }
    }
}

/// Elastic properties of one material (Table 1 of the paper).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Poisson's ratio.
    pub poisson: Real,
    /// Shear modulus G (Pa).
    pub shear_modulus_pa: Real,
    /// Density (kg/m³).
    pub density_kg_m3: Real,
}

impl MaterialSpec {
    /// As an engine material.
    pub fn material(&self) -> Material {
        Material::from_shear(self.shear_modulus_pa, self.poisson, self.density_kg_m3)
    }
}

/// `[materials]`: billet (ν 0.344, G 1.08e7 Pa, ρ 244.67 kg/m³) and steel (ν 0.3, G 7.9e10 Pa,
/// ρ 7850 kg/m³) by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Materials {
    /// Billet material.
    pub billet: MaterialSpec,
    /// Steel (box, chain, bars, cylinder, floor).
    pub steel: MaterialSpec,
}

impl Default for Materials {
    fn default() -> Self {
        Self {
            billet: MaterialSpec { poisson: 0.344, shear_modulus_pa: 1.08e7, density_kg_m3: 244.67 },
            steel: MaterialSpec { poisson: 0.3, shear_modulus_pa: 7.9e10, density_kg_m3: 7850.0 },
        }
    }
}

/// `[contact]`: billet–billet (e 0.668, μs 0.352, μr 0.026) and billet–steel (e 0.572, μs 0.377,
/// μr 0.039) by default (Table 1). Steel–steel never touches.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Contacts {
    /// Billet on billet.
    pub billet_billet: PairParams,
    /// Billet on steel.
    pub billet_steel: PairParams,
}

impl Default for Contacts {
    fn default() -> Self {
        Self {
            billet_billet: PairParams { restitution: 0.668, static_friction: 0.352, rolling_friction: 0.026 },
            billet_steel: PairParams { restitution: 0.572, static_friction: 0.377, rolling_friction: 0.039 },
        }
    }
}

/// How billets are supplied once the chain runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeedMode {
    /// No supply (the paper's experiment): the box empties.
    #[default]
    Off,
    /// Billets added at `rate_per_s` into the top of the box.
    Rate,
    /// Billets added (at most at `rate_per_s`) whenever fewer than `level` are in the box.
    Level,
}

/// `[feed]`: what a planter's supply does in the field; off by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Feed {
    /// Mode; default `off`.
    pub mode: FeedMode,
    /// Rate (billets/s); default 4.
    pub rate_per_s: Real,
    /// Level to top up to (billets in the box); default 150.
    pub level: u32,
}

impl Default for Feed {
    fn default() -> Self {
        Self { mode: FeedMode::Off, rate_per_s: 4.0, level: 150 }
    }
}

/// `[stl]`: the device from CAD (optional). Meshes in metres × `scale`, in the world frame of the
/// parametric device (x across, y into the box, z up, origin on the lower sprocket axis); the rake
/// bar in its own frame (x across, y along the chain with the upper face at y = 0 and the bar at
/// y < 0, z normal to the chain with the chain surface at z = 0). The chain path stays the `[chain]`
/// loop; the box volume for counting billets left is the seed box mesh's bounding box.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StlDevice {
    /// Seed box (walls and floor), fixed.
    pub seed_box: PathBuf,
    /// Chain plate, fixed (replaces the parametric plate beside the chain).
    pub chain_plate: Option<PathBuf>,
    /// One rake bar (replaces the parametric bar).
    pub rake_bar: Option<PathBuf>,
    /// Scale to metres; default 1.
    #[serde(default = "one")]
    pub scale: Real,
}

fn one() -> Real {
    1.0
}

/// `[record]`: billet states saved for `canetwin analyze` (off by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Record {
    /// Interval between saved states (s); 0 (default) = none.
    pub every_s: Real,
}

impl Default for Record {
    fn default() -> Self {
        Self { every_s: 0.0 }
    }
}

/// A whole seed-filling configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeedFillingConfig {
    /// Time step and duration.
    pub simulation: Simulation,
    /// The chain.
    pub chain: Chain,
    /// The seed box.
    #[serde(rename = "box")]
    pub seed_box: SeedBox,
    /// Counting.
    pub counting: Counting,
    /// Billets.
    pub billets: Billets,
    /// Materials.
    pub materials: Materials,
    /// Contact parameters.
    pub contact: Contacts,
    /// Supply of billets.
    pub feed: Feed,
    /// Device from STL files.
    pub stl: Option<StlDevice>,
    /// Recorded states.
    pub record: Record,
    /// `[extensions.<mechanism>]`: model extensions of the diagnosis catalogue; default none
    /// ([`crate::extensions`]).
    pub extensions: crate::extensions::Extensions,
}

/// A scenario configuration: parsed from TOML, validated with errors that name file, line and key,
/// with an embedded default. Bring it into scope to call `load`, `embedded` or `validate`.
pub trait ScenarioConfig: serde::de::DeserializeOwned + Sized {
    /// Name and text of the embedded default file.
    const EMBEDDED: (&'static str, &'static str);

    /// Checks every value; the error names the key and its line.
    fn validate(&self, src: &Source) -> Result<(), ConfigError>;

    /// Parses and validates.
    fn from_source(source: Source) -> Result<Loaded<Self>, ConfigError> {
        let config: Self = source.parse()?;
        config.validate(&source)?;
        Ok(Loaded { config, source })
    }

    /// Reads and validates a file.
    fn load(path: &Path) -> Result<Loaded<Self>, ConfigError> {
        Self::from_source(Source::read(path)?)
    }

    /// The embedded default.
    fn embedded() -> Loaded<Self> {
        let (name, text) = Self::EMBEDDED;
        Self::from_source(Source::from_text(name, text)).expect("the embedded default configuration is valid")
    }
}

/// A configuration with where it came from (for errors and provenance).
#[derive(Clone, Debug)]
pub struct Loaded<T> {
    /// The parsed configuration.
    pub config: T,
    /// Its source text and name.
    pub source: Source,
}

fn check(src: &Source, ok: bool, key: &str, msg: &str) -> Result<(), ConfigError> {
    if ok { Ok(()) } else { Err(src.invalid(key, msg)) }
}

fn pos(x: Real) -> bool {
    x.is_finite() && x > 0.0
}

/// The largest length of the device's parts a configuration may give (m): far beyond any planter, and
/// small enough that its geometry stays finite.
pub const MAX_LENGTH_M: Real = 100.0;

/// A length of the device: positive and at most [`MAX_LENGTH_M`].
fn length(x: Real) -> bool {
    pos(x) && x <= MAX_LENGTH_M
}

fn check_common(
    src: &Source,
    sim: &Simulation,
    billets: &Billets,
    mats: &Materials,
    contact: &Contacts,
) -> Result<(), ConfigError> {
    check(src, sim.time_step_s.is_finite() && sim.time_step_s >= 0.0, "simulation.time_step_s", "must be >= 0")?;
    check(
        src,
        pos(sim.time_step_fraction) && sim.time_step_fraction <= 1.0,
        "simulation.time_step_fraction",
        "must be in (0, 1]",
    )?;
    check(src, pos(sim.end_time_s), "simulation.end_time_s", "must be > 0")?;
    check(src, pos(sim.skin_m), "simulation.skin_m", "must be > 0")?;
    if let RollingModel::Epsd { damping_ratio } = sim.contact_law.rolling {
        check(
            src,
            damping_ratio.is_finite() && damping_ratio >= 0.0,
            "simulation.contact_law",
            "rolling damping_ratio must be >= 0",
        )?;
    }
    check(src, billets.spheres >= 1, "billets.spheres", "must be >= 1")?;
    check(src, pos(billets.rate_per_s), "billets.rate_per_s", "must be > 0")?;
    if let Err(m) = billets.diameter().validate() {
        return Err(src.invalid("billets.diameter_mean_m", m));
    }
    check(
        src,
        billets.length_m.is_finite() && (billets.spheres == 1 || billets.length_m > billets.diameter_max_m),
        "billets.length_m",
        "must exceed the largest diameter for a multi-sphere billet",
    )?;
    // These files give G, from which E is derived.
    for (name, m) in [("materials.billet", &mats.billet), ("materials.steel", &mats.steel)] {
        if let Err(e) = m.material().validate() {
            let field = if e.field == "youngs_modulus_pa" { "shear_modulus_pa" } else { e.field };
            return Err(src.invalid(&format!("{name}.{field}"), e.message));
        }
    }
    for (name, p) in
        [("contact.billet_billet", &contact.billet_billet), ("contact.billet_steel", &contact.billet_steel)]
    {
        if let Err(e) = p.validate() {
            return Err(src.invalid(&format!("{name}.{}", e.field), e.message));
        }
    }
    // An explicit step above the smallest billet sphere's Rayleigh time is unstable (EDEM's guidance is
    // 10-40 % of it; `time_step_fraction` sets it that way).
    let t_r = rayleigh_time_s(0.5 * billets.diameter_min_m, &mats.billet.material());
    check(
        src,
        sim.time_step_s <= t_r,
        "simulation.time_step_s",
        &format!("must not exceed the billets' Rayleigh time, {t_r:.3e} s (10-40 % of it is usual)"),
    )?;
    Ok(())
}

impl ScenarioConfig for SeedFillingConfig {
    const EMBEDDED: (&'static str, &'static str) = ("config/seed_filling.toml (embedded)", DEFAULT_SEED_FILLING);

    fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        check_common(src, &self.simulation, &self.billets, &self.materials, &self.contact)?;
        let c = &self.chain;
        check(src, (90.0..=135.0).contains(&c.angle_deg), "chain.angle_deg", "must be in [90, 135] degrees")?;
        check(src, length(c.pitch_m), "chain.pitch_m", "must be in (0, 100] m")?;
        check(src, c.sprocket_teeth >= 3, "chain.sprocket_teeth", "must be >= 3")?;
        check(src, c.links > c.sprocket_teeth, "chain.links", "must exceed sprocket_teeth")?;
        check(src, length(c.width_m), "chain.width_m", "must be in (0, 100] m")?;
        check(src, pos(c.speed_mps), "chain.speed_mps", "must be > 0 (a chain at rest counts no bar)")?;
        check(src, c.start_s.is_finite() && c.start_s >= 0.0, "chain.start_s", "must be >= 0")?;
        check(src, c.rake_bars >= 1, "chain.rake_bars", "must be >= 1")?;
        check(src, length(c.bar_height_m), "chain.bar_height_m", "must be in (0, 100] m")?;
        check(src, length(c.bar_thickness_m), "chain.bar_thickness_m", "must be in (0, 100] m")?;
        check(src, c.bar_phase_m.is_finite(), "chain.bar_phase_m", "must be finite")?;
        check(src, c.plate_recess_m.is_finite() && c.plate_recess_m >= 0.0, "chain.plate_recess_m", "must be >= 0")?;
        let b = &self.seed_box;
        check(
            src,
            length(b.width_m) && b.width_m >= c.width_m,
            "box.width_m",
            "must be >= chain.width_m and at most 100 m",
        )?;
        check(src, length(b.depth_m), "box.depth_m", "must be in (0, 100] m")?;
        check(src, length(b.height_m), "box.height_m", "must be in (0, 100] m")?;
        check(src, (0.0..80.0).contains(&b.floor_side_slope_deg), "box.floor_side_slope_deg", "must be in [0, 80)")?;
        check(src, (0.0..80.0).contains(&b.floor_back_slope_deg), "box.floor_back_slope_deg", "must be in [0, 80)")?;
        check(
            src,
            b.floor_flat_width_m >= 0.0 && b.floor_flat_width_m <= b.width_m,
            "box.floor_flat_width_m",
            "must be in [0, box.width_m]",
        )?;
        let k = &self.counting;
        let straight = c.centre_distance_m();
        check(
            src,
            k.line_below_top_m > 0.0 && k.line_below_top_m < straight,
            "counting.line_below_top_m",
            "must lie on the straight upward run (0 < value < centre distance)",
        )?;
        check(src, pos(k.pocket_length_m), "counting.pocket_length_m", "must be > 0")?;
        check(src, pos(k.pocket_height_m), "counting.pocket_height_m", "must be > 0")?;
        check(src, k.pocket_side_margin_m >= 0.0, "counting.pocket_side_margin_m", "must be >= 0")?;
        check(src, k.speed_tolerance >= 0.0, "counting.speed_tolerance", "must be >= 0")?;
        let f = &self.feed;
        check(src, pos(f.rate_per_s), "feed.rate_per_s", "must be > 0")?;
        check(src, self.record.every_s >= 0.0, "record.every_s", "must be >= 0")?;
        if let Some(stl) = &self.stl {
            check(src, pos(stl.scale), "stl.scale", "must be > 0")?;
        }
        self.validate_extensions(src, "extensions.")
    }
}

impl SeedFillingConfig {
    /// Checks `[extensions]` against this device (a bar index on the chain, a bar left standing).
    /// Keys are reported under `prefix` (`extensions.` in a config, empty in an overlay file).
    pub fn validate_extensions(&self, src: &Source, prefix: &str) -> Result<(), ConfigError> {
        self.extensions.validate(src, prefix)?;
        if let Some(d) = &self.extensions.defective_rake_bar {
            check(
                src,
                d.bar_index < self.chain.rake_bars,
                &format!("{prefix}defective_rake_bar.bar_index"),
                "must be below chain.rake_bars",
            )?;
            check(
                src,
                d.height_loss_m < self.chain.bar_height_m,
                &format!("{prefix}defective_rake_bar.height_loss_m"),
                "must be below chain.bar_height_m",
            )?;
        }
        check_billets_and_materials(src, &self.billets, &self.contact, &self.extensions, prefix)
    }

    /// Mass of a billet of the mean diameter (kg): the union of its spheres (a straight row of
    /// [`SeedFillingConfig::effective_billets`]) at the billet density of
    /// [`SeedFillingConfig::effective_materials`]. A bend does not change it.
    pub fn mean_billet_mass_kg(&self) -> Real {
        let b = self.effective_billets();
        let rho = self.effective_materials().billet.density_kg_m3;
        if b.spheres <= 1 {
            let r = 0.5 * b.diameter_mean_m;
            return 4.0 / 3.0 * std::f64::consts::PI * r * r * r * rho;
        }
        canetwin_dem::dynamics::ClumpTemplate::row(b.spheres as usize, b.diameter_mean_m, b.length_m, rho, 96).mass_kg
    }

    /// `[billets]` with `[extensions.billet_shape]`'s overrides ([`billets_with`]).
    pub fn effective_billets(&self) -> Billets {
        billets_with(&self.billets, &self.extensions)
    }

    /// The billets' clump shape ([`shape_with`] of [`SeedFillingConfig::effective_billets`]).
    pub fn billet_shape(&self) -> ShapeSpec {
        shape_with(&self.effective_billets(), &self.extensions)
    }

    /// `[materials]` with `[extensions.material_parameters]` ([`materials_with`]).
    pub fn effective_materials(&self) -> Materials {
        materials_with(&self.materials, &self.extensions)
    }

    /// `[contact]` with `[extensions.material_parameters]`'s factors ([`contacts_with`]; kept below 1
    /// by [`SeedFillingConfig::validate_extensions`]).
    pub fn effective_contacts(&self) -> Contacts {
        contacts_with(&self.contact, &self.extensions)
    }

    /// This configuration with the overlay's mechanisms laid over its own `[extensions]`, checked against
    /// the device (errors name the overlay file `src`).
    pub fn with_overlay(&self, overlay: &crate::extensions::Extensions, src: &Source) -> Result<Self, ConfigError> {
        let mut c = self.clone();
        c.extensions = self.extensions.overlaid(overlay);
        c.validate_extensions(src, "")?;
        Ok(c)
    }

    /// Time step (s): `time_step_s`, or the fraction of the Rayleigh time of the smallest sphere (of the
    /// billets and billet material after `[extensions]`: [`SeedFillingConfig::effective_billets`],
    /// [`SeedFillingConfig::effective_materials`]).
    pub fn time_step_s(&self) -> Real {
        time_step(&self.simulation, &self.effective_billets(), &self.effective_materials())
    }
}

/// `billets` with `ext`'s `[billet_shape]` overrides: `length_m` and `diameter_mean_m` (m) replace the
/// configured values when > 0. When the new mean diameter lies outside [`diameter_min_m`,
/// `diameter_max_m`], both bounds are widened symmetrically by the shift of the mean |new − old| (m), so
/// that the truncated normal still straddles its mean; the standard deviation is kept. Without the
/// extension, `billets` itself.
pub fn billets_with(billets: &Billets, ext: &crate::extensions::Extensions) -> Billets {
    let mut b = billets.clone();
    if let Some(s) = &ext.billet_shape {
        if s.length_m > 0.0 {
            b.length_m = s.length_m;
        }
        if s.diameter_mean_m > 0.0 {
            let shift = (s.diameter_mean_m - b.diameter_mean_m).abs();
            b.diameter_mean_m = s.diameter_mean_m;
            if !(b.diameter_min_m..=b.diameter_max_m).contains(&b.diameter_mean_m) {
                b.diameter_min_m -= shift;
                b.diameter_max_m += shift;
            }
        }
    }
    b
}

/// The clump shape of `billets` (after [`billets_with`]): [`Billets::shape`]; with `ext`'s
/// `[billet_shape]` `bent_fraction` > 0 and `bend_deg` > 0 a mix in which that share of the billets (drawn
/// by the factory's seeded stream) is the row bent by `bend_deg` (degrees) at its middle sphere
/// ([`ShapeSpec::BentRow`]) and the rest straight.
pub fn shape_with(billets: &Billets, ext: &crate::extensions::Extensions) -> ShapeSpec {
    let straight = billets.shape();
    match (&ext.billet_shape, &straight) {
        (Some(s), ShapeSpec::Row { spheres, length_m }) if s.bent_fraction > 0.0 && s.bend_deg > 0.0 => {
            let bent = ShapeSpec::BentRow { spheres: *spheres, length_m: *length_m, bend_deg: s.bend_deg };
            ShapeSpec::Mix {
                parts: vec![
                    ShapePart { weight: 1.0 - s.bent_fraction, shape: straight.clone() },
                    ShapePart { weight: s.bent_fraction, shape: bent },
                ],
            }
        }
        _ => straight,
    }
}

/// `materials` with `ext`'s `[material_parameters]`: `billet_density_kg_m3` > 0 replaces the billet
/// density (kg/m³). Without the extension, `materials` itself.
pub fn materials_with(materials: &Materials, ext: &crate::extensions::Extensions) -> Materials {
    let mut m = materials.clone();
    if let Some(p) = &ext.material_parameters
        && p.billet_density_kg_m3 > 0.0
    {
        m.billet.density_kg_m3 = p.billet_density_kg_m3;
    }
    m
}

/// `contact` with `ext`'s `[material_parameters]` factors (dimensionless): the billet–billet and
/// billet–steel static friction each times its own factor, both rolling frictions times
/// `rolling_friction_factor`, both restitution coefficients times `restitution_factor`. Without the
/// extension, `contact` itself.
pub fn contacts_with(contact: &Contacts, ext: &crate::extensions::Extensions) -> Contacts {
    let mut c = contact.clone();
    if let Some(p) = &ext.material_parameters {
        c.billet_billet.static_friction *= p.billet_billet_friction_factor;
        c.billet_steel.static_friction *= p.billet_steel_friction_factor;
        for q in [&mut c.billet_billet, &mut c.billet_steel] {
            q.rolling_friction *= p.rolling_friction_factor;
            q.restitution *= p.restitution_factor;
        }
    }
    c
}

/// Checks `ext`'s `[billet_shape]` and `[material_parameters]` against `billets` and `contact`: the new
/// billets' diameter distribution valid, a multi-sphere billet longer than its largest diameter, bent
/// billets of 3 spheres or more, both restitution coefficients times the factor below 1. Keys are
/// reported under `prefix`.
fn check_billets_and_materials(
    src: &Source,
    billets: &Billets,
    contact: &Contacts,
    ext: &crate::extensions::Extensions,
    prefix: &str,
) -> Result<(), ConfigError> {
    if let Some(s) = &ext.billet_shape {
        let b = billets_with(billets, ext);
        if let Err(m) = b.diameter().validate() {
            return Err(src.invalid(&format!("{prefix}billet_shape.diameter_mean_m"), m));
        }
        check(
            src,
            b.spheres == 1 || b.length_m > b.diameter_max_m,
            &format!("{prefix}billet_shape.length_m"),
            &format!(
                "the billet length must exceed the largest diameter ({} m) for a multi-sphere billet",
                b.diameter_max_m
            ),
        )?;
        check(
            src,
            s.bent_fraction == 0.0 || s.bend_deg == 0.0 || b.spheres >= 3,
            &format!("{prefix}billet_shape.bent_fraction"),
            "bent billets need billets.spheres >= 3",
        )?;
    }
    if let Some(m) = &ext.material_parameters {
        check(
            src,
            contact.billet_billet.restitution * m.restitution_factor < 1.0
                && contact.billet_steel.restitution * m.restitution_factor < 1.0,
            &format!("{prefix}material_parameters.restitution_factor"),
            "the restitution coefficients times this factor must stay below 1",
        )?;
    }
    Ok(())
}

fn time_step(sim: &Simulation, billets: &Billets, mats: &Materials) -> Real {
    if sim.time_step_s > 0.0 {
        sim.time_step_s
    } else {
        sim.time_step_fraction * rayleigh_time_s(0.5 * billets.diameter_min_m, &mats.billet.material())
    }
}

/// `[cylinder]` of the angle-of-repose test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cylinder {
    /// Inner diameter (m); default 0.40.
    pub inner_diameter_m: Real,
    /// Height (m); default 1.2.
    pub height_m: Real,
    /// Lifting speed (m/s); default 0.033.
    pub lift_speed_mps: Real,
}

impl Default for Cylinder {
    fn default() -> Self {
        Self { inner_diameter_m: 0.40, height_m: 1.2, lift_speed_mps: 0.033 }
    }
}

/// `[measure]` of the angle-of-repose test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Measure {
    /// Thickness of the slice through the pile's axis (m); default 0.050 (the paper's).
    pub slice_thickness_m: Real,
    /// The bed (before lifting) and the pile (after) are at rest when the total kinetic energy is
    /// below this (J); default 2e-4 (800 billets at a mean speed of about 1 cm/s).
    pub rest_kinetic_energy_j: Real,
    /// Minimum settling time after the last billet is generated (s); default 0.5.
    pub min_settle_s: Real,
    /// Give up (error) after this much simulated time (s); default 60.
    pub max_time_s: Real,
    /// Fraction of billet centres inside the base radius used by the height/radius method; default
    /// 0.98 (a few billets roll away from every real pile).
    pub base_quantile: Real,
    /// Profile points above this fraction of the pile height are the top cap, left out of the slice
    /// fit; default 0.85.
    pub cap_fraction: Real,
    /// Profile points below this fraction of the pile height are the toe, left out; default 0.15.
    pub toe_fraction: Real,
    /// Width of the profile bins along the slice (m); default 0.03 (about one billet diameter).
    pub bin_width_m: Real,
    /// Slices through the pile's axis, at equal azimuth steps over 180°; the angle is the mean over their
    /// 2 × `slices` side profiles. Default 4; 1 is the paper's single slice, whose two profiles of about
    /// eight points each scatter by ±4° between sides on an 800-billet pile.
    pub slices: u32,
}

impl Default for Measure {
    fn default() -> Self {
        Self {
            slice_thickness_m: 0.050,
            rest_kinetic_energy_j: 2e-4,
            min_settle_s: 0.5,
            max_time_s: 60.0,
            base_quantile: 0.98,
            cap_fraction: 0.85,
            toe_fraction: 0.15,
            bin_width_m: 0.03,
            slices: 4,
        }
    }
}

/// A whole angle-of-repose configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReposeConfig {
    /// Time step; `end_time_s` is unused (the test ends when the pile is at rest).
    pub simulation: Simulation,
    /// The hollow cylinder.
    pub cylinder: Cylinder,
    /// Billets (default count 800 here).
    pub billets: Billets,
    /// Materials.
    pub materials: Materials,
    /// Contact parameters.
    pub contact: Contacts,
    /// Measuring.
    pub measure: Measure,
    /// `[extensions.<mechanism>]`: the diagnosis catalogue's mechanisms that change the billets,
    /// `billet_shape` and `material_parameters` ([`crate::extensions`]); default none. The others act on
    /// the device or its drive and are an error here.
    pub extensions: crate::extensions::Extensions,
}

impl Default for ReposeConfig {
    fn default() -> Self {
        Self {
            simulation: Simulation::default(),
            cylinder: Cylinder::default(),
            billets: Billets { count: 800, rate_per_s: 400.0, ..Billets::default() },
            materials: Materials::default(),
            contact: Contacts::default(),
            measure: Measure::default(),
            extensions: crate::extensions::Extensions::default(),
        }
    }
}

impl ScenarioConfig for ReposeConfig {
    const EMBEDDED: (&'static str, &'static str) = ("config/angle_of_repose.toml (embedded)", DEFAULT_ANGLE_OF_REPOSE);

    fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        check_common(src, &self.simulation, &self.billets, &self.materials, &self.contact)?;
        let c = &self.cylinder;
        check(src, pos(c.inner_diameter_m), "cylinder.inner_diameter_m", "must be > 0")?;
        check(src, pos(c.height_m), "cylinder.height_m", "must be > 0")?;
        check(src, pos(c.lift_speed_mps), "cylinder.lift_speed_mps", "must be > 0")?;
        let m = &self.measure;
        check(src, pos(m.slice_thickness_m), "measure.slice_thickness_m", "must be > 0")?;
        check(src, pos(m.rest_kinetic_energy_j), "measure.rest_kinetic_energy_j", "must be > 0")?;
        check(src, m.min_settle_s >= 0.0, "measure.min_settle_s", "must be >= 0")?;
        check(src, pos(m.max_time_s), "measure.max_time_s", "must be > 0")?;
        check(src, m.base_quantile > 0.5 && m.base_quantile <= 1.0, "measure.base_quantile", "must be in (0.5, 1]")?;
        check(
            src,
            0.0 <= m.toe_fraction && m.toe_fraction < m.cap_fraction && m.cap_fraction <= 1.0,
            "measure.cap_fraction",
            "need 0 <= toe_fraction < cap_fraction <= 1",
        )?;
        check(src, pos(m.bin_width_m), "measure.bin_width_m", "must be > 0")?;
        check(src, (1..=36).contains(&m.slices), "measure.slices", "must be in 1..=36")?;
        self.validate_extensions(src, "extensions.")
    }
}

impl ReposeConfig {
    /// Time step (s): `time_step_s`, or the fraction of the Rayleigh time of the smallest sphere (of the
    /// billets and billet material after `[extensions]`).
    pub fn time_step_s(&self) -> Real {
        time_step(&self.simulation, &self.effective_billets(), &self.effective_materials())
    }

    /// Checks `[extensions]`: only `billet_shape` and `material_parameters` apply to the test, each valid
    /// for these billets. Keys are reported under `prefix` (`extensions.` in a config, empty in an overlay).
    pub fn validate_extensions(&self, src: &Source, prefix: &str) -> Result<(), ConfigError> {
        let e = &self.extensions;
        e.validate(src, prefix)?;
        if let Some(name) = e.active().into_iter().find(|m| !REPOSE_MECHANISMS.contains(m)) {
            return Err(src.invalid(
                &format!("{prefix}{name}"),
                "acts on the seed meter or its drive, not on the billets: the angle-of-repose test takes only billet_shape and material_parameters",
            ));
        }
        check_billets_and_materials(src, &self.billets, &self.contact, e, prefix)
    }

    /// This configuration with the overlay's mechanisms laid over its own `[extensions]`, checked (errors
    /// name the overlay file `src`).
    pub fn with_overlay(&self, overlay: &crate::extensions::Extensions, src: &Source) -> Result<Self, ConfigError> {
        let mut c = self.clone();
        c.extensions = self.extensions.overlaid(overlay);
        c.validate_extensions(src, "")?;
        Ok(c)
    }

    /// `[billets]` with `[extensions.billet_shape]`'s overrides ([`billets_with`]).
    pub fn effective_billets(&self) -> Billets {
        billets_with(&self.billets, &self.extensions)
    }

    /// The billets' clump shape ([`shape_with`] of [`ReposeConfig::effective_billets`]).
    pub fn billet_shape(&self) -> ShapeSpec {
        shape_with(&self.effective_billets(), &self.extensions)
    }

    /// `[materials]` with `[extensions.material_parameters]` ([`materials_with`]).
    pub fn effective_materials(&self) -> Materials {
        materials_with(&self.materials, &self.extensions)
    }

    /// `[contact]` with `[extensions.material_parameters]`'s factors ([`contacts_with`]).
    pub fn effective_contacts(&self) -> Contacts {
        contacts_with(&self.contact, &self.extensions)
    }
}

/// The catalogue's mechanisms the angle-of-repose test takes: those that change the billets.
pub const REPOSE_MECHANISMS: [&str; 2] = ["billet_shape", "material_parameters"];
