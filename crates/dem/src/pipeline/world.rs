//! The DEM world and its time step.
//!
//! Memory layout: bodies (clumps) are a compact `Vec` of plain structs; each body's spheres are
//! contiguous in a sphere array that holds exactly what the contact kernel reads (position, velocity
//! of the centre, body angular velocity, lever arm from the body's centre of mass, radius, body mass,
//! material). Contact histories and contact flags are parallel arrays aligned with the neighbour
//! list; each pair's share for its second sphere sits at the pair's place in the list's transposed
//! order, so that phase C reads a sphere's shares contiguously. A step has three data-parallel phases — (A) integrate bodies and place their spheres,
//! (B) evaluate contacts row by row of the pair list plus wall contacts sphere by sphere,
//! (C) sum forces per body in a fixed order and finish the integration — so results are bitwise
//! identical for any number of threads.

use super::choice::ThreadChoice;
use super::observer::{ContactKind, ContactReport, Observer, StepView};
use super::par::{TransposedWriter, chunks, shared_chunks, split_at_bounds};
use super::team::{Team, map_parts, map_parts_timed};
use crate::boundary::{KinematicBody, KinematicId, Pose, Prepared, Wall, WallHit, WallId, plane_contact};
use crate::contact::ContactHistory;
use crate::contact::batch::{BATCH as LANES, PairBatch, PairSide};
use crate::dynamics::{ClumpTemplate, Integrator, Rotation4, omega_from_angular_momentum};
use crate::factory::ParticleFactory;
use crate::geometry::neighbor::{CellGrid, NeighborList};
use crate::material::{ContactOptions, MaterialId, MaterialTable, RollingModel};
use crate::math::{Aabb, Quat, Real, Vec3};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Instant;

/// Stable identifier of a body (never reused within a world).
pub type BodyId = u64;
/// Index of a clump template in the world.
pub type TemplateId = usize;

/// Global simulation parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimParams {
    /// Time step (s).
    pub time_step_s: Real,
    /// Gravitational acceleration (m/s²); default (0, 0, −9.81).
    #[serde(default = "default_gravity")]
    pub gravity_mps2: [Real; 3],
    /// Integration scheme; default velocity Verlet.
    #[serde(default)]
    pub integrator: Integrator,
    /// Contact law options (rolling model, normal-force clamp).
    #[serde(default)]
    pub contact: ContactOptions,
    /// Verlet skin (m): pairs within r_i + r_j + skin are listed; the list is rebuilt when a sphere has
    /// moved skin/2. `None` (default) = 0.5 × the largest sphere radius at the first step.
    #[serde(default)]
    pub skin_m: Option<Real>,
    /// Bodies whose centre of mass leaves this box are removed (billets thrown out); `None` keeps all.
    #[serde(default)]
    pub domain: Option<Aabb>,
    /// Integrate the orientation of plain spheres (one-sphere bodies centred on their centre of mass).
    /// Default `false`: a plain sphere's orientation enters nothing of its motion or its contacts, so
    /// it is kept at its initial value (as LIGGGHTS's `nve/sphere` keeps none) and every position,
    /// velocity, angular velocity and force is the same bits either way (tested); `true` rotates it
    /// with its ω like any body, for output that shows spheres turning. Clumps always rotate.
    #[serde(default)]
    pub sphere_orientation: bool,
}

fn default_gravity() -> [Real; 3] {
    [0.0, 0.0, -9.81]
}

impl SimParams {
    /// Parameters with time step `dt` (s) and defaults for the rest.
    pub fn new(time_step_s: Real) -> Self {
        Self {
            time_step_s,
            gravity_mps2: default_gravity(),
            integrator: Integrator::default(),
            contact: ContactOptions::default(),
            skin_m: None,
            domain: None,
            sphere_orientation: false,
        }
    }
}

/// How to add a body.
#[derive(Clone, Debug)]
pub struct BodySpec {
    /// Template id from [`DemWorld::add_template`].
    pub template: TemplateId,
    /// Material of all its spheres.
    pub material: MaterialId,
    /// Position of the centre of mass (m).
    pub position: Vec3,
    /// Orientation of the template's design frame in the world.
    pub orientation: Quat,
    /// Velocity of the centre of mass (m/s).
    pub velocity: Vec3,
    /// Angular velocity (rad/s).
    pub omega: Vec3,
}

/// State of a body as seen from outside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// Stable id.
    pub id: BodyId,
    /// Template id.
    pub template: TemplateId,
    /// Centre of mass (m).
    pub position: Vec3,
    /// Velocity (m/s).
    pub velocity: Vec3,
    /// Orientation of the template's design frame.
    pub orientation: Quat,
    /// Angular velocity (rad/s).
    pub omega: Vec3,
    /// Angular momentum about the centre of mass (kg·m²/s).
    pub angular_momentum: Vec3,
    /// Mass (kg).
    pub mass: Real,
    /// Contact force received in the last step (N), gravity excluded.
    pub contact_force: Vec3,
    /// Contact torque about the centre of mass received in the last step (N·m).
    pub contact_torque: Vec3,
}

/// Wall-clock time per stage of the step (s), summed over steps: where the time goes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageTimers {
    /// Integration and sphere placement (phases A and C: half kicks, drift, rotation, force sums).
    pub integrate_s: Real,
    /// Of which the first half (phase A: half kick, drift, rotation, sphere placement).
    pub first_half_s: Real,
    /// Neighbour-list builds (cell grid, rows, history transfer, spatial sort, wall candidates).
    pub neighbor_s: Real,
    /// Contact evaluation: sphere pairs and walls (phase B) and its bookkeeping.
    pub contacts_s: Real,
    /// Kinematic loads, observer, removal, factories.
    pub other_s: Real,
    /// Steps timed.
    pub steps: u64,
}

/// Counters of the last step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    /// Sphere pairs in the neighbour list.
    pub listed_pairs: usize,
    /// Sphere–sphere contacts (overlapping pairs).
    pub pair_contacts: usize,
    /// Sphere–wall contacts.
    pub wall_contacts: usize,
    /// Sphere–wall queries made (the walls listed as candidates of each sphere at the last build).
    pub wall_candidates: usize,
    /// Neighbour-list builds since the start.
    pub list_builds: u64,
}

#[derive(Clone, Debug)]
struct Body {
    id: BodyId,
    x: Vec3,
    v: Vec3,
    q: Quat,
    l: Vec3,
    w: Vec3,
    mass: Real,
    inv_mass: Real,
    inv_inertia: Vec3,
    isotropic: bool,
    /// One sphere at the centre of mass (a plain sphere): its sphere moves with the body, no lever arm.
    centred: bool,
    template: u32,
    first: u32,
    count: u32,
    force: Vec3,
    torque: Vec3,
}

impl Body {
    /// Whether its orientation is integrated: always for a clump, for a plain sphere only with
    /// [`SimParams::sphere_orientation`] (`sphere_orientation`).
    #[inline(always)]
    fn rotates(&self, sphere_orientation: bool) -> bool {
        !self.centred || sphere_orientation
    }
}

/// What the contact kernel reads about a sphere.
#[derive(Clone, Copy, Debug, Default)]
struct SphereKin {
    x: Vec3,
    v: Vec3,
    w: Vec3,
    arm: Vec3,
    r: Real,
    m: Real,
    mat: MaterialId,
    body: u32,
}

/// A pair's share for its second sphere, kept in the transposed order of the list (phase C reads the
/// shares of one sphere contiguously). Written only for the second spheres [`ShareRoute`] sends
/// through the array (and for every pair while contact reports are on); zero otherwise, and zero
/// again once phase C has summed it.
#[derive(Clone, Copy, Debug, Default)]
struct JShare {
    /// Force on the first sphere (N); the second gets its negative.
    f: Vec3,
    /// Torque on the second sphere's body (N·m); the first sphere's share is summed in phase B.
    tj: Vec3,
}

/// One thread's part of the pair results in phase B: the pairs' contact flags in list order, and
/// their second-sphere shares, either summed directly per second sphere (`jacc`, the part's own
/// spheres) or written at the pairs' transposed positions (see [`ShareRoute`]).
struct PairSink<'p> {
    active: &'p mut [bool],
    shares: TransposedWriter<'p, JShare>,
    /// The part's spheres' sums of their shares as second sphere: `jacc[j - first]`.
    jacc: &'p mut [(Vec3, Vec3)],
    /// The part's first sphere.
    first: usize,
    /// The second spheres summed directly (the end of the part's spheres); all others take their
    /// shares through the array.
    direct: std::ops::Range<usize>,
    /// Contact reports on: every share through the array, and a pair that stops touching zeroes its.
    reports: bool,
}

impl PairSink<'_> {
    /// Records the touching pair `slot` (counted from the part's first pair) with second sphere `j`.
    #[inline(always)]
    fn set(&mut self, slot: usize, j: usize, f: Vec3, tj: Vec3) {
        self.active[slot] = true;
        if self.direct.contains(&j) {
            // Summed here in list order, from zero, as phase C sums the array's shares.
            let a = &mut self.jacc[j - self.first];
            a.0 -= f;
            a.1 += tj;
        } else {
            self.shares.write(slot, JShare { f, tj });
        }
    }

    /// Clears pair `slot` if it was touching; returns whether it was.
    #[inline(always)]
    fn clear(&mut self, slot: usize) -> bool {
        let was = self.active[slot];
        if was {
            self.active[slot] = false;
            if self.reports {
                self.shares.write(slot, JShare::default());
            }
        }
        was
    }
}

/// Which second spheres take their pair shares through the transposed array (`pair_shares`, summed
/// and zeroed in phase C) rather than directly into a per-sphere sum in phase B (`sphere_jacc`, as
/// LIGGGHTS's `newton on` adds `f[j]`): in each part of phase B's split, the spheres from its start
/// up to the last second sphere of an earlier part's pair, which receive shares from two threads;
/// with one part, none. Both ways sum a sphere's shares from zero in ascending order of the first
/// sphere, so the route changes no bit, while the direct sums spare the array's traffic, which at
/// 20,000 spheres outgrew the caches.
struct ShareRoute {
    /// Phase B's sphere bounds (first 0, last the sphere count).
    bounds: Vec<usize>,
    /// Per part, the end of its spheres that take their shares through the array.
    direct_from: Vec<usize>,
}

impl ShareRoute {
    /// The route for phase B's split `bounds` of the current list, whose `reach[i]` is one past the
    /// largest second sphere of rows `0..i`; `reports`: every share through the array.
    fn new(bounds: &[usize], reach: &[u32], reports: bool) -> Self {
        let direct_from =
            bounds.windows(2).map(|w| if reports { w[1] } else { (reach[w[0]] as usize).clamp(w[0], w[1]) }).collect();
        ShareRoute { bounds: bounds.to_vec(), direct_from }
    }

    /// The spheres in `range` whose shares went through the array, as ascending ranges.
    fn array_ranges(&self, range: std::ops::Range<usize>) -> Vec<std::ops::Range<usize>> {
        self.bounds
            .iter()
            .zip(&self.direct_from)
            .map(|(&a, &b)| a.max(range.start)..b.min(range.end))
            .filter(|r| !r.is_empty())
            .collect()
    }
}

#[derive(Clone, Copy, Debug)]
struct WallContact {
    sphere: u32,
    wall: u32,
    point: Vec3,
    normal: Vec3,
    overlap: Real,
    force: Vec3,
    wall_torque: Vec3,
    hist: ContactHistory,
}

/// The walls in the world frame at their owners' current poses.
fn prepared_walls<'a>(walls: &'a [Wall], kinematic: &[KinematicBody]) -> Vec<Prepared<'a>> {
    walls
        .iter()
        .map(|w| {
            let k = &kinematic[w.body];
            w.prepare(&Pose { position: k.position, orientation: k.orientation })
        })
        .collect()
}

/// How fast each thread does a phase's work, measured: the contact phase's cost model (pairs, contacts,
/// walls) and the integration's sphere count are only proxies of time, and one thread may run slower
/// than the other on the same work (it fetches what the caller's serial steps between the phases last
/// touched; on this project's 2-core machine the helper thread took 25-55 % longer on equal halves of
/// the filling device). Each part's share of the work is its measured speed (work per second over the
/// last 16 steps) relative to the others', averaged with the previous share. Only the split follows the
/// timing: every body, pair and sum is computed the same way in the same order whichever part it falls
/// in, so results stay bitwise identical.
#[derive(Clone, Debug, Default)]
struct PartBalance {
    /// Share of the work of each part (sum 1); empty until measured.
    share: Vec<Real>,
    /// Work (the partition's units) and time (s) of each part since the last update.
    work: Vec<Real>,
    time: Vec<Real>,
}

impl PartBalance {
    /// The shares for `parts` parts: the measured ones, or equal ones before any measurement (or when
    /// the number of parts changed).
    fn shares(&self, parts: usize) -> Vec<Real> {
        if self.share.len() == parts { self.share.clone() } else { vec![1.0 / parts as Real; parts] }
    }

    /// Adds one phase run: the work and the time (s) of each part.
    fn record(&mut self, work: &[Real], time: &[Real]) {
        if self.work.len() != work.len() {
            self.work = vec![0.0; work.len()];
            self.time = vec![0.0; work.len()];
        }
        for k in 0..work.len() {
            self.work[k] += work[k];
            self.time[k] += time[k];
        }
    }

    /// Turns the accumulated work and time into new shares (half the new speeds, half the old shares)
    /// and starts accumulating afresh.
    fn update(&mut self) {
        let n = self.work.len();
        if n < 2 || self.time.iter().any(|&t| t <= 0.0) || self.work.iter().any(|&w| w <= 0.0) {
            self.work.clear();
            self.time.clear();
            return;
        }
        let speed: Vec<Real> = self.work.iter().zip(&self.time).map(|(w, t)| w / t).collect();
        let total: Real = speed.iter().sum();
        let old = self.shares(n);
        // At least a fifth of an equal share, so that one bad sample (a descheduled thread) cannot
        // starve a part.
        let lo = 0.2 / n as Real;
        self.share = speed.iter().zip(&old).map(|(s, o)| (0.5 * o + 0.5 * s / total).max(lo)).collect();
        let sum: Real = self.share.iter().sum();
        for s in &mut self.share {
            *s /= sum;
        }
        self.work.clear();
        self.time.clear();
    }
}

/// The team, unless the step under way runs `alone` (borrows only the team field).
fn active(team: &Option<Team>, alone: bool) -> Option<&Team> {
    if alone { None } else { team.as_ref() }
}

/// The number of spheres in each part between consecutive sphere `bounds`.
fn sphere_counts(bounds: &[usize]) -> Vec<Real> {
    bounds.windows(2).map(|w| (w[1] - w[0]) as Real).collect()
}

/// Adds contact `l`'s force and torque on its first sphere (of a pair, or the sphere of a wall
/// contact) to that sphere's sums `a` (N, N·m); returns the force.
#[inline(always)]
fn add_first_side(a: &mut (Vec3, Vec3), batch: &PairBatch, l: usize) -> Vec3 {
    let f = batch.force(l);
    a.0 += f;
    a.1 += batch.torque_i(l);
    f
}

/// The first half of velocity Verlet for `bodies`: half kick of the velocity and the angular momentum,
/// drift of the centre, and the rotation with its new ω. The rotations run four bodies of a kind
/// (isotropic or not) at a time ([`Rotation4`]: the same bits as one at a time), so that their chains
/// of square roots and divisions overlap. Unless `sphere_orientation` ([`SimParams`]), a plain
/// sphere's orientation stays and it gets its ω = L / I alone, the isotropic ω of the rotation.
fn first_half_kick(bodies: &mut [Body], dt: Real, sphere_orientation: bool) {
    let rotate = |bodies: &mut [Body], idx: &[usize; 4], n: usize, isotropic: bool| {
        // Unused lanes repeat the last body; their results are dropped.
        let lane = |k: usize| &bodies[idx[k.min(n - 1)]];
        let mut r = Rotation4 {
            q: std::array::from_fn(|k| lane(k).q),
            inv_inertia: std::array::from_fn(|k| lane(k).inv_inertia),
            l: std::array::from_fn(|k| lane(k).l),
            w: [Vec3::zeros(); 4],
        };
        r.run(dt, isotropic);
        for k in 0..n {
            let b = &mut bodies[idx[k]];
            (b.q, b.w) = (r.q[k], r.w[k]);
        }
    };
    // Bodies waiting for their rotation: [not isotropic, isotropic].
    let mut pending = [([0usize; 4], 0usize); 2];
    for k in 0..bodies.len() {
        let b = &mut bodies[k];
        // Work on locals and store once: re-reading fields just written through wider or narrower
        // stores stalls on store forwarding.
        let (mut x, mut v, mut l) = (b.x, b.v, b.l);
        v += b.force * (0.5 * dt * b.inv_mass);
        x += v * dt;
        l += b.torque * (0.5 * dt);
        (b.x, b.v, b.l) = (x, v, l);
        if !b.rotates(sphere_orientation) {
            b.w = l * b.inv_inertia.x;
            continue;
        }
        let iso = b.isotropic;
        let (idx, n) = &mut pending[iso as usize];
        idx[*n] = k;
        *n += 1;
        if *n == 4 {
            rotate(bodies, idx, 4, iso);
            *n = 0;
        }
    }
    let [(idx0, n0), (idx1, n1)] = pending;
    if n0 > 0 {
        rotate(bodies, &idx0, n0, false);
    }
    if n1 > 0 {
        rotate(bodies, &idx1, n1, true);
    }
}

/// ω of a body with orientation `q` and angular momentum `l` (isotropic shortcut ω = L / I).
#[inline(always)]
fn omega_of(b: &Body, q: &Quat, l: &Vec3) -> Vec3 {
    if b.isotropic { l * b.inv_inertia.x } else { omega_from_angular_momentum(q, &b.inv_inertia, l) }
}

thread_local! {
    /// Each thread's contact batch, kept from step to step: zeroing a new one (14 KB) every step
    /// showed in profiles.
    static BATCH: std::cell::Cell<Option<Box<PairBatch>>> = const { std::cell::Cell::new(None) };
}

/// Wall contacts of the last step, kept in the parts the contact phase made them in (contiguous sphere
/// ranges, in order) instead of concatenated: copying them into one array made the main thread pull
/// every other thread's contacts across cores each step.
#[derive(Clone, Debug, Default)]
struct WallStore {
    parts: Vec<WallPart>,
}

#[derive(Clone, Debug, Default)]
struct WallPart {
    /// First sphere of the part.
    first: usize,
    /// Local offsets into `contacts`, one per sphere of the part plus one.
    start: Vec<u32>,
    contacts: Vec<WallContact>,
}

impl WallStore {
    /// One part holding per-sphere lists given in sphere order.
    fn single(start: Vec<u32>, contacts: Vec<WallContact>) -> Self {
        Self { parts: vec![WallPart { first: 0, start, contacts }] }
    }

    /// The contacts of sphere `i` (empty for a sphere newer than the store).
    #[inline]
    fn of_sphere(&self, i: usize) -> &[WallContact] {
        for p in &self.parts {
            if i >= p.first && i + 1 < p.first + p.start.len() {
                let k = i - p.first;
                return &p.contacts[p.start[k] as usize..p.start[k + 1] as usize];
            }
        }
        &[]
    }

    /// Number of contacts of the spheres in `range`: from each part's offsets at the ends of its
    /// overlap with `range`, not sphere by sphere.
    fn count_in(&self, range: std::ops::Range<usize>) -> usize {
        self.parts
            .iter()
            .map(|p| {
                let end = p.first + p.start.len().saturating_sub(1);
                let (lo, hi) = (range.start.max(p.first), range.end.min(end));
                if lo < hi { (p.start[hi - p.first] - p.start[lo - p.first]) as usize } else { 0 }
            })
            .sum()
    }

    /// All contacts in sphere order.
    fn iter(&self) -> impl Iterator<Item = &WallContact> {
        self.parts.iter().flat_map(|p| p.contacts.iter())
    }

    fn len(&self) -> usize {
        self.parts.iter().map(|p| p.contacts.len()).sum()
    }
}

/// A DEM simulation: materials, bodies, walls, kinematic bodies, factories and the step.
pub struct DemWorld {
    /// Global parameters (time step, gravity, integrator, contact options).
    pub params: SimParams,
    /// Materials and pair parameters.
    pub materials: MaterialTable,
    time: Real,
    steps: u64,
    next_id: BodyId,
    templates: Vec<Arc<ClumpTemplate>>,
    bodies: Vec<Body>,
    kin: Vec<SphereKin>,
    /// Sphere centre and radius (m), packed: all the pair loop reads for a listed pair that does not
    /// touch (most of them), one cache line for two spheres. Written with `kin` in phase A.
    xr: Vec<[Real; 4]>,
    offsets: Vec<Vec3>,
    kinematic: Vec<KinematicBody>,
    walls: Vec<Wall>,
    factories: Vec<ParticleFactory>,
    nlist: NeighborList,
    /// Per listed pair: its tangential history ξ (m).
    pair_xi: Vec<Vec3>,
    /// Per listed pair under the `epsd` rolling model: its elastic rolling torque (N·m); empty under the
    /// others, which keep none (half the pairs' history traffic).
    pair_roll: Vec<Vec3>,
    /// Per listed pair: whether it touched in the last contact phase (or arrived with a history).
    pair_active: Vec<bool>,
    /// Per listed pair, in the transposed order: its share for the second sphere (see [`ShareRoute`]).
    pair_shares: Vec<JShare>,
    /// Per sphere (length N + 1): one past the largest second sphere of the rows before it.
    pair_reach: Vec<u32>,
    /// Per sphere: force and torque (about its body's centre) from its own row of pairs and its walls.
    sphere_acc: Vec<(Vec3, Vec3)>,
    /// Per sphere: the sum of its shares as second sphere summed directly in phase B (see
    /// [`ShareRoute`]); zero outside a step.
    sphere_jacc: Vec<(Vec3, Vec3)>,
    /// Phase B's route of the step under way, which phase C follows.
    route: Option<ShareRoute>,
    /// Whether pair forces are kept for [`StepView::contacts`](super::StepView::contacts).
    contact_reports: bool,
    /// Whether the last contact phase ran with contact reports on.
    reports_ready: bool,
    /// Per sphere: the cost of its contact work in the last step (listed pairs, contacts, walls), which
    /// balances the contact phase between threads.
    row_cost: Vec<u32>,
    wall_contacts: WallStore,
    /// The wall-contact parts of the step before last, whose buffers phase B's part k refills (they
    /// were allocated on the thread that runs part k, so no buffer is freed on another thread than the
    /// one that made it, which in glibc's per-thread arenas moves their bookkeeping between cores).
    wall_spare: Vec<WallPart>,
    /// Loads on the kinematic bodies from the last step's wall contacts, summed in sphere order on
    /// first request (most steps of a run never ask, and the sum reads every thread's contacts).
    kin_loads: std::sync::OnceLock<Vec<(Vec3, Vec3)>>,
    /// Reference points of the kinematic bodies at the end of the last step (the torque arms).
    load_ref: Vec<Vec3>,
    /// Per sphere (CSR), the walls to test: walls within r + skin at the last list build, and walls
    /// of unbounded shape on moving bodies (always tested).
    wall_cand_start: Vec<u32>,
    /// Pose of each kinematic body at the last list build, and the reach of its walls (m): the list
    /// is rebuilt when a body's walls may have moved skin/2 since.
    kin_ref: Vec<(Pose, Real)>,
    wall_cand: Vec<u32>,
    skin: Real,
    grain: usize,
    team: Option<Team>,
    /// Whether the team or this thread alone runs the steps (timed now and then).
    choice: ThreadChoice,
    /// The choice for the step under way: run on this thread alone.
    alone: bool,
    timers: StageTimers,
    /// Cached partitions (by sphere count, by pairs) and what they were computed for.
    parts_cache: [Vec<usize>; 2],
    /// How fast each thread measured in the integration phases and in the contact phase.
    balance: [PartBalance; 2],
    parts_key: Option<(usize, usize, usize, u64, usize)>,
    needs_rebuild: bool,
    stats: StepStats,
}

impl DemWorld {
    /// An empty world.
    pub fn new(params: SimParams, materials: MaterialTable) -> Self {
        Self {
            params,
            materials,
            time: 0.0,
            steps: 0,
            next_id: 0,
            templates: Vec::new(),
            bodies: Vec::new(),
            kin: Vec::new(),
            xr: Vec::new(),
            offsets: Vec::new(),
            kinematic: Vec::new(),
            walls: Vec::new(),
            factories: Vec::new(),
            nlist: NeighborList::default(),
            pair_xi: Vec::new(),
            pair_roll: Vec::new(),
            pair_active: Vec::new(),
            pair_shares: Vec::new(),
            pair_reach: vec![0],
            sphere_acc: Vec::new(),
            sphere_jacc: Vec::new(),
            route: None,
            contact_reports: false,
            reports_ready: false,
            row_cost: Vec::new(),
            wall_contacts: WallStore::default(),
            wall_spare: Vec::new(),
            kin_loads: std::sync::OnceLock::new(),
            load_ref: Vec::new(),
            wall_cand_start: vec![0],
            wall_cand: Vec::new(),
            kin_ref: Vec::new(),
            skin: 0.0,
            grain: 64,
            team: None,
            choice: ThreadChoice::default(),
            alone: false,
            timers: StageTimers::default(),
            parts_cache: [Vec::new(), Vec::new()],
            balance: [PartBalance::default(), PartBalance::default()],
            parts_key: None,
            needs_rebuild: true,
            stats: StepStats::default(),
        }
    }

    /// Whether a world stepped by more than one thread times, now and then, a few steps on one
    /// thread against as many with the team and runs on one thread while that is at least 5 % faster
    /// (default `true`; see `pipeline::choice`). The results are the same bits either way; only the
    /// speed differs. `false` keeps the team on every step (the tests of the parallel path do).
    pub fn set_adaptive_threads(&mut self, on: bool) {
        self.choice.enabled = on;
    }

    /// Steps run by the thread team (the rest ran on the calling thread alone: one thread was chosen
    /// as faster, or no team was asked for).
    pub fn team_steps(&self) -> u64 {
        self.choice.team_steps()
    }

    /// Simulated time (s).
    pub fn time(&self) -> Real {
        self.time
    }

    /// Sets the simulated time (s), e.g. to start a scenario at t ≠ 0.
    pub fn set_time(&mut self, t: Real) {
        self.time = t;
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Sets the smallest number of bodies or spheres per thread (default 64). The number of threads is
    /// that of the rayon pool the step runs in. Results do not depend on either: they only decide how
    /// work is split.
    pub fn set_parallel_grain(&mut self, grain: usize) {
        self.grain = grain.max(1);
    }

    /// Counters of the last step.
    pub fn stats(&self) -> StepStats {
        self.stats
    }

    /// Registers a clump template.
    pub fn add_template(&mut self, t: ClumpTemplate) -> TemplateId {
        self.templates.push(Arc::new(t));
        self.templates.len() - 1
    }

    /// A template by id.
    pub fn template(&self, id: TemplateId) -> &ClumpTemplate {
        &self.templates[id]
    }

    /// Adds a kinematic body.
    pub fn add_kinematic(&mut self, k: KinematicBody) -> KinematicId {
        let mut k = k;
        k.update(self.time);
        self.kinematic.push(k);
        self.kin_loads = std::sync::OnceLock::new();
        self.needs_rebuild = true;
        self.kinematic.len() - 1
    }

    /// Adds a wall (its owner must exist).
    pub fn add_wall(&mut self, w: Wall) -> WallId {
        assert!(w.body < self.kinematic.len(), "wall owner must be added first");
        self.walls.push(w);
        self.needs_rebuild = true;
        self.walls.len() - 1
    }

    /// Adds a fixed wall, creating a fixed kinematic body to own it.
    pub fn add_fixed_wall(&mut self, name: &str, shape: crate::boundary::WallShape, material: MaterialId) -> WallId {
        let k = self.add_kinematic(KinematicBody::new(name, crate::boundary::Motion::Fixed));
        self.add_wall(Wall { name: name.to_string(), shape, material, body: k })
    }

    /// Adds a particle factory; it inserts bodies at the end of each step.
    pub fn add_factory(&mut self, f: ParticleFactory) {
        self.factories.push(f);
    }

    /// The factories.
    pub fn factories(&self) -> &[ParticleFactory] {
        &self.factories
    }

    /// Walls.
    pub fn walls(&self) -> &[Wall] {
        &self.walls
    }

    /// Kinematic bodies.
    pub fn kinematic_bodies(&self) -> &[KinematicBody] {
        &self.kinematic
    }

    /// Mutable access to a kinematic body (its motion, start time…).
    pub fn kinematic_mut(&mut self, id: KinematicId) -> &mut KinematicBody {
        &mut self.kinematic[id]
    }

    /// Sets the pose and velocities of an externally driven kinematic body for the next step:
    /// position of the reference point (m), orientation, velocity (m/s), angular velocity (rad/s).
    pub fn set_kinematic_state(
        &mut self,
        id: KinematicId,
        position: Vec3,
        orientation: Quat,
        velocity: Vec3,
        omega: Vec3,
    ) {
        let k = &mut self.kinematic[id];
        k.position = position;
        k.orientation = orientation;
        k.velocity = velocity;
        k.omega = omega;
    }

    /// Force (N) and torque about its reference point (N·m) the kinematic body received from the
    /// spheres in the last step.
    pub fn kinematic_load(&self, id: KinematicId) -> (Vec3, Vec3) {
        self.kin_loads.get_or_init(|| self.compute_kinematic_loads())[id]
    }

    /// Adds a body and returns its id.
    pub fn add_body(&mut self, spec: &BodySpec) -> BodyId {
        let t = self.templates[spec.template].clone();
        let q = spec.orientation * t.to_design;
        let inv_inertia = t.principal_inertia.map(|i| 1.0 / i);
        let isotropic =
            t.len() == 1 || ((t.principal_inertia.x - t.principal_inertia.z).abs() <= 1e-12 * t.principal_inertia.z);
        let inv_inertia = if isotropic { Vec3::repeat(inv_inertia.sum() / 3.0) } else { inv_inertia };
        let w = spec.omega;
        let inertia_world =
            |v: &Vec3| q.transform_vector(&q.inverse_transform_vector(v).component_mul(&t.principal_inertia));
        let id = self.next_id;
        self.next_id += 1;
        let first = self.kin.len() as u32;
        let b = Body {
            id,
            x: spec.position,
            v: spec.velocity,
            q,
            l: inertia_world(&w),
            w,
            mass: t.mass_kg,
            inv_mass: 1.0 / t.mass_kg,
            inv_inertia,
            isotropic,
            centred: t.len() == 1 && t.offsets[0] == Vec3::zeros(),
            template: spec.template as u32,
            first,
            count: t.len() as u32,
            // Until its first contact evaluation a new body feels gravity alone.
            force: Vec3::from(self.params.gravity_mps2) * t.mass_kg,
            torque: Vec3::zeros(),
        };
        for (o, &r) in t.offsets.iter().zip(&t.radii) {
            let arm = q.transform_vector(o);
            self.kin.push(SphereKin {
                x: b.x + arm,
                v: b.v + w.cross(&arm),
                w,
                arm,
                r,
                m: b.mass,
                mat: spec.material,
                body: self.bodies.len() as u32,
            });
            self.offsets.push(*o);
        }
        self.bodies.push(b);
        self.needs_rebuild = true;
        id
    }

    /// Number of bodies.
    pub fn body_count(&self) -> usize {
        self.bodies.len()
    }

    /// Number of spheres.
    pub fn sphere_count(&self) -> usize {
        self.kin.len()
    }

    /// State of the body at index `k` (0..body_count; indices shift when bodies are removed).
    pub fn body_state_at(&self, k: usize) -> BodyState {
        let b = &self.bodies[k];
        let t = &self.templates[b.template as usize];
        BodyState {
            id: b.id,
            template: b.template as usize,
            position: b.x,
            velocity: b.v,
            orientation: b.q * t.to_design.inverse(),
            omega: b.w,
            angular_momentum: b.l,
            mass: b.mass,
            contact_force: b.force - self.gravity() * b.mass,
            contact_torque: b.torque,
        }
    }

    /// State of a body by id (linear search; use [`DemWorld::body_state_at`] in loops).
    pub fn body_state(&self, id: BodyId) -> Option<BodyState> {
        self.bodies.iter().position(|b| b.id == id).map(|k| self.body_state_at(k))
    }

    /// Sphere centres (m) and radii (m) of the body at index `k`.
    pub fn body_spheres(&self, k: usize) -> impl Iterator<Item = (Vec3, Real)> + '_ {
        let b = &self.bodies[k];
        self.kin[b.first as usize..(b.first + b.count) as usize].iter().map(|s| (s.x, s.r))
    }

    /// All sphere centres (m), radii (m) and owning body indices.
    pub fn spheres(&self) -> impl Iterator<Item = (Vec3, Real, usize)> + '_ {
        self.kin.iter().map(|s| (s.x, s.r, s.body as usize))
    }

    /// Gravity vector (m/s²).
    pub fn gravity(&self) -> Vec3 {
        Vec3::from(self.params.gravity_mps2)
    }

    /// Total kinetic energy, translational + rotational (J).
    pub fn kinetic_energy(&self) -> Real {
        self.bodies.iter().map(|b| 0.5 * b.mass * b.v.norm_squared() + 0.5 * b.w.dot(&b.l)).sum()
    }

    /// Gravitational potential energy relative to the origin (J).
    pub fn potential_energy(&self) -> Real {
        let g = self.gravity();
        self.bodies.iter().map(|b| -b.mass * g.dot(&b.x)).sum()
    }

    /// Sets the velocity (m/s) and angular velocity (rad/s) of the body at index `k`.
    pub fn set_body_velocity(&mut self, k: usize, v: Vec3, w: Vec3) {
        let t = self.templates[self.bodies[k].template as usize].clone();
        let b = &mut self.bodies[k];
        b.v = v;
        b.w = w;
        b.l = b.q.transform_vector(&b.q.inverse_transform_vector(&w).component_mul(&t.principal_inertia));
        let (first, count) = (b.first as usize, b.count as usize);
        for s in &mut self.kin[first..first + count] {
            s.v = v + w.cross(&s.arm);
            s.w = w;
        }
    }

    /// Advances one time step.
    pub fn step(&mut self) {
        self.step_with(&mut super::observer::NullObserver);
    }

    /// Advances `n` steps.
    pub fn run(&mut self, n: u64, obs: &mut dyn Observer) {
        for _ in 0..n {
            self.step_with(obs);
        }
    }

    /// Advances one time step and reports to `obs`.
    pub fn step_with(&mut self, obs: &mut dyn Observer) {
        let dt = self.params.time_step_s;
        let t_new = self.time + dt;
        self.ensure_team();
        self.alone = self.team.is_some() && self.choice.serial_now();
        if self.skin <= 0.0 {
            let rmax = self.kin.iter().map(|s| s.r).fold(0.0, Real::max);
            self.skin = self.params.skin_m.unwrap_or(0.5 * rmax);
        }
        if self.steps == 0 && self.params.integrator == Integrator::VelocityVerlet {
            // Velocity Verlet needs the forces at t0 for its first half kick (LIGGGHTS's setup()):
            // evaluate them once without advancing anything (dt = 0 leaves the histories unchanged).
            for k in &mut self.kinematic {
                k.update(self.time);
            }
            self.phase_a(0.0);
            self.rebuild();
            self.phase_b(0.0);
            let _ = self.phase_c(0.0, false);
        }
        let t0 = Instant::now();
        for k in &mut self.kinematic {
            k.update(t_new);
        }
        let max_disp2 = self.phase_a(dt);
        let t1 = Instant::now();
        let half = 0.5 * self.skin;
        if self.needs_rebuild || max_disp2 > half * half || self.walls_moved_beyond(half) {
            self.rebuild();
        }
        let t2 = Instant::now();
        self.phase_b(dt);
        let t3 = Instant::now();
        let outside = self.phase_c(dt, true);
        let t4 = Instant::now();
        self.kin_loads = std::sync::OnceLock::new();
        self.load_ref.clear();
        self.load_ref.extend(self.kinematic.iter().map(|k| k.position));
        self.time = t_new;
        self.steps += 1;
        obs.after_step(&StepView { world: self });
        if outside {
            self.remove_outside(obs);
        }
        self.run_factories(obs);
        let t5 = Instant::now();
        if self.team.is_some() {
            self.choice.record(self.alone, (t5 - t0).as_secs_f64());
        }
        let tm = &mut self.timers;
        tm.integrate_s += (t1 - t0).as_secs_f64() + (t4 - t3).as_secs_f64();
        tm.first_half_s += (t1 - t0).as_secs_f64();
        tm.neighbor_s += (t2 - t1).as_secs_f64();
        tm.contacts_s += (t3 - t2).as_secs_f64();
        tm.other_s += (t5 - t4).as_secs_f64();
        tm.steps += 1;
    }

    /// Wall-clock time spent in each stage since the world was made (or the timers reset).
    pub fn timers(&self) -> StageTimers {
        self.timers
    }

    /// Resets the stage timers.
    pub fn reset_timers(&mut self) {
        self.timers = StageTimers::default();
    }

    /// Phase A: first half of the integration, then sphere placement. Returns the largest squared
    /// sphere displacement since the last list build.
    fn phase_a(&mut self, dt: Real) -> Real {
        let verlet = self.params.integrator == Integrator::VelocityVerlet;
        let sphere_orientation = self.params.sphere_orientation;
        let body_bounds = self.body_partition(false);
        let sphere_bounds = self.sphere_bounds(&body_bounds);
        let offsets = &self.offsets;
        let ref_pos = &self.nlist.ref_pos;
        let have_ref = ref_pos.len() == self.kin.len();
        let body_parts = split_at_bounds(&mut self.bodies, &body_bounds);
        self.xr.resize(self.kin.len(), [0.0; 4]);
        let kin_parts = split_at_bounds(&mut self.kin, &sphere_bounds);
        let xr_parts = split_at_bounds(&mut self.xr, &sphere_bounds);
        type Part<'p> = ((&'p mut [Body], &'p mut [SphereKin]), &'p mut [[Real; 4]]);
        let work = |((bodies, kin), xr): Part<'_>| -> Real {
            let base = kin.first().map(|_| bodies[0].first as usize).unwrap_or(0);
            if verlet {
                first_half_kick(bodies, dt, sphere_orientation);
            }
            let mut max2: Real = 0.0;
            for b in bodies.iter() {
                let (x, v, q, w) = (b.x, b.v, b.q, b.w);
                let s0 = b.first as usize - base;
                for (k, s) in kin[s0..s0 + b.count as usize].iter_mut().enumerate() {
                    let (arm, sx, sv) = if b.centred {
                        (Vec3::zeros(), x, v)
                    } else {
                        let arm = q.transform_vector(&offsets[b.first as usize + k]);
                        (arm, x + arm, v + w.cross(&arm))
                    };
                    s.arm = arm;
                    s.x = sx;
                    s.v = sv;
                    s.w = w;
                    xr[s0 + k] = [sx.x, sx.y, sx.z, s.r];
                    if have_ref {
                        max2 = max2.max((sx - ref_pos[b.first as usize + k]).norm_squared());
                    }
                }
            }
            max2
        };
        let parts: Vec<_> = body_parts.into_iter().zip(kin_parts).zip(xr_parts).collect();
        let (max2, times): (Vec<Real>, Vec<Real>) =
            map_parts_timed(active(&self.team, self.alone), parts, work).into_iter().unzip();
        let max2 = max2.into_iter().fold(0.0, Real::max);
        self.record_part_times(false, &sphere_counts(&sphere_bounds), &times);
        if have_ref { max2 } else { Real::INFINITY }
    }

    /// Renumbers bodies (and their spheres) in the order of the grid cell their centre lies in, so that
    /// neighbours in space are neighbours in memory (as LIGGGHTS's `atom_modify sort`). Contact
    /// histories follow their pairs. Only worth it, and only done, above 256 bodies.
    fn sort_spatially(&mut self, cell: Real) {
        let nb = self.bodies.len();
        if nb <= 256 {
            return;
        }
        let mut lo = Vec3::repeat(Real::INFINITY);
        let mut hi = Vec3::repeat(Real::NEG_INFINITY);
        for b in &self.bodies {
            lo = lo.inf(&b.x);
            hi = hi.sup(&b.x);
        }
        // Longest axis first: the threads' contiguous parts then become slabs across the longest side,
        // whose faces (where one thread reads what another wrote) are the smallest.
        let ext = hi - lo;
        let mut axes = [0usize, 1, 2];
        axes.sort_by(|&a, &b| ext[b].total_cmp(&ext[a]).then(a.cmp(&b)));
        let inv = 1.0 / cell;
        let mut keys: Vec<(u64, u32)> = self
            .bodies
            .iter()
            .enumerate()
            .map(|(k, b)| {
                let c = (b.x - lo) * inv;
                let q = |a: usize| (c[a].max(0.0) as u64).min(0x1f_ffff);
                ((q(axes[0]) << 42) | (q(axes[1]) << 21) | q(axes[2]), k as u32)
            })
            .collect();
        keys.sort_unstable();
        if keys.iter().enumerate().all(|(k, e)| e.1 as usize == k) {
            return;
        }
        self.reorder_bodies(keys.iter().map(|e| e.1 as usize));
    }

    /// Rebuilds the body, sphere and wall-contact arrays with the bodies `order` (old indices, each at
    /// most once; bodies not listed are dropped) and renumbers the pair list and its histories to
    /// match. The pair results are reset as after a list build.
    fn reorder_bodies(&mut self, order: impl Iterator<Item = usize>) {
        let mut map: Vec<Option<u32>> = vec![None; self.kin.len()];
        let mut bodies = Vec::with_capacity(self.bodies.len());
        let mut kin = Vec::with_capacity(self.kin.len());
        let mut offsets = Vec::with_capacity(self.kin.len());
        let mut wall_start = Vec::with_capacity(self.kin.len() + 1);
        wall_start.push(0u32);
        let mut wall_contacts = Vec::with_capacity(self.wall_contacts.len());
        for old in order {
            let b = &self.bodies[old];
            let mut nb = b.clone();
            nb.first = kin.len() as u32;
            for s in b.first as usize..(b.first + b.count) as usize {
                let new_s = kin.len() as u32;
                map[s] = Some(new_s);
                let mut sk = self.kin[s];
                sk.body = bodies.len() as u32;
                kin.push(sk);
                offsets.push(self.offsets[s]);
                for c in self.wall_contacts.of_sphere(s) {
                    wall_contacts.push(WallContact { sphere: new_s, ..*c });
                }
                wall_start.push(wall_contacts.len() as u32);
            }
            bodies.push(nb);
        }
        let (list, xi, roll) = if self.pair_roll.is_empty() {
            let (list, xi) = self.nlist.renumber(&map, kin.len(), &self.pair_xi, |x: Vec3| -x);
            (list, xi, Vec::new())
        } else {
            let both: Vec<(Vec3, Vec3)> = self.pair_xi.iter().copied().zip(self.pair_roll.iter().copied()).collect();
            let (list, both) = self.nlist.renumber(&map, kin.len(), &both, |(x, r): (Vec3, Vec3)| (-x, -r));
            let (xi, roll) = both.into_iter().unzip();
            (list, xi, roll)
        };
        self.nlist = list;
        self.pair_xi = xi;
        self.pair_roll = roll;
        self.reset_pair_results();
        self.bodies = bodies;
        self.kin = kin;
        self.offsets = offsets;
        self.wall_contacts = WallStore::single(wall_start, wall_contacts);
    }

    /// Fresh pair results for the current list. Phase B clears a pair's history only when it was
    /// active (its contact just opened), so a pair that arrives with a history counts as active until
    /// it is evaluated.
    fn reset_pair_results(&mut self) {
        let zero = Vec3::zeros();
        self.pair_active = (0..self.pair_xi.len())
            .map(|k| self.pair_xi[k] != zero || self.pair_roll.get(k).is_some_and(|r| *r != zero))
            .collect();
        self.pair_shares = vec![JShare::default(); self.pair_xi.len()];
        let nl = &self.nlist;
        let mut reach = 0u32;
        self.pair_reach = std::iter::once(0)
            .chain((0..nl.row_start.len().saturating_sub(1)).map(|i| {
                reach = nl.row(i).map(|k| nl.cols[k] + 1).fold(reach, u32::max);
                reach
            }))
            .collect();
    }

    fn rebuild(&mut self) {
        let rmax0 = self.kin.iter().map(|s| s.r).fold(0.0, Real::max);
        self.sort_spatially(2.0 * rmax0 + self.skin);
        self.xr = self.kin.iter().map(|s| [s.x.x, s.x.y, s.x.z, s.r]).collect();
        let pos: Vec<Vec3> = self.kin.iter().map(|s| s.x).collect();
        let radius: Vec<Real> = self.kin.iter().map(|s| s.r).collect();
        let body: Vec<u32> = self.kin.iter().map(|s| s.body).collect();
        let rmax = radius.iter().copied().fold(0.0, Real::max);
        let grid = CellGrid::new(&pos, 2.0 * rmax + self.skin);
        let ranges = chunks(pos.len(), self.grain, self.threads());
        let skin = self.skin;
        let blocks = map_parts(active(&self.team, self.alone), ranges, |r| grid.rows(r, &pos, &radius, &body, skin));
        let list = NeighborList::assemble(blocks, &pos, self.nlist.builds + 1);
        self.pair_xi = list.transfer(&self.nlist, &self.pair_xi);
        if !self.pair_roll.is_empty() {
            self.pair_roll = list.transfer(&self.nlist, &self.pair_roll);
        }
        self.nlist = list;
        self.reset_pair_results();
        self.needs_rebuild = false;
        // Wall candidates: a wall farther than r + skin can only reach a sphere after the sphere or the
        // wall moved skin/2, which triggers a rebuild (walls of unbounded shape on moving bodies are
        // always tested).
        let mut reach = vec![0.0; self.kinematic.len()];
        for w in &self.walls {
            reach[w.body] = Real::max(reach[w.body], w.reach_m());
        }
        self.kin_ref = self
            .kinematic
            .iter()
            .zip(&reach)
            .map(|(k, &r)| (Pose { position: k.position, orientation: k.orientation }, r))
            .collect();
        let fixed: Vec<bool> = self
            .walls
            .iter()
            .map(|w| {
                matches!(self.kinematic[w.body].motion, crate::boundary::Motion::Fixed) || reach[w.body].is_finite()
            })
            .collect();
        let prepared = prepared_walls(&self.walls, &self.kinematic);
        // Sphere by sphere, in parallel parts of consecutive spheres (the walls of a device are many,
        // and a caller alone here kept the other threads waiting); the parts join in sphere order.
        let (kin, skin) = (&self.kin, self.skin);
        let ranges = chunks(kin.len(), self.grain, self.threads());
        let blocks = map_parts(active(&self.team, self.alone), ranges, |r| {
            let (mut scratch, mut mesh_out, mut hits) = (Vec::new(), Vec::new(), Vec::new());
            let mut ends = Vec::with_capacity(r.len());
            let mut cand = Vec::new();
            for s in &kin[r] {
                for (wi, p) in prepared.iter().enumerate() {
                    let keep = if fixed[wi] {
                        hits.clear();
                        p.sphere_contacts(&s.x, s.r + skin, &mut scratch, &mut mesh_out, &mut hits);
                        !hits.is_empty()
                    } else {
                        true
                    };
                    if keep {
                        cand.push(wi as u32);
                    }
                }
                ends.push(cand.len() as u32);
            }
            (ends, cand)
        });
        let mut start = Vec::with_capacity(self.kin.len() + 1);
        start.push(0u32);
        let mut cand = Vec::new();
        for (ends, part) in blocks {
            let base = cand.len() as u32;
            start.extend(ends.iter().map(|e| e + base));
            cand.extend(part);
        }
        self.wall_cand_start = start;
        self.wall_cand = cand;
    }

    /// Whether the walls of some moving body may have moved more than `limit` (m) since the last list
    /// build: translation of its reference point plus rotation angle × reach.
    fn walls_moved_beyond(&self, limit: Real) -> bool {
        if self.kin_ref.len() != self.kinematic.len() {
            return true;
        }
        self.kinematic.iter().zip(&self.kin_ref).any(|(k, (p0, reach))| {
            if !reach.is_finite() || matches!(k.motion, crate::boundary::Motion::Fixed) {
                return false;
            }
            let dx = (k.position - p0.position).norm();
            let rot = if *reach > 0.0 { (k.orientation * p0.orientation.inverse()).angle() * reach } else { 0.0 };
            dx + rot > limit
        })
    }

    /// Phase B: contact forces of every listed pair, and wall contacts of every sphere.
    fn phase_b(&mut self, dt: Real) {
        let n = self.kin.len();
        let bp = self.body_partition(true);
        let sb = self.sphere_bounds(&bp);
        let ranges: Vec<std::ops::Range<usize>> = sb.windows(2).map(|w| w[0]..w[1]).collect();
        let row_bounds: Vec<usize> =
            std::iter::once(0).chain(ranges.iter().map(|r| self.nlist.row_start[r.end] as usize)).collect();
        let route = ShareRoute::new(&sb, &self.pair_reach, self.contact_reports);
        self.sphere_jacc.resize(n, (Vec3::zeros(), Vec3::zeros()));
        let reports = self.contact_reports;
        let out_parts: Vec<PairSink<'_>> = split_at_bounds(&mut self.pair_active, &row_bounds)
            .into_iter()
            .zip(TransposedWriter::split(&mut self.pair_shares, self.nlist.transpose(), &row_bounds))
            .zip(split_at_bounds(&mut self.sphere_jacc, &sb))
            .zip(sb.windows(2).zip(&route.direct_from))
            .map(|(((active, shares), jacc), (w, &direct_from))| PairSink {
                active,
                shares,
                jacc,
                first: w[0],
                direct: direct_from..w[1],
                reports,
            })
            .collect();
        // The `epsd` model's rolling torques, kept only under it (zero for pairs listed before it was on).
        if matches!(self.params.contact.rolling, RollingModel::Epsd { .. }) {
            self.pair_roll.resize(self.pair_xi.len(), Vec3::zeros());
        } else {
            self.pair_roll = Vec::new();
        }
        let xi_parts = split_at_bounds(&mut self.pair_xi, &row_bounds);
        let roll_parts: Vec<&mut [Vec3]> = if self.pair_roll.is_empty() {
            (1..row_bounds.len()).map(|_| <&mut [Vec3]>::default()).collect()
        } else {
            split_at_bounds(&mut self.pair_roll, &row_bounds)
        };
        let hist_parts: Vec<(&mut [Vec3], &mut [Vec3])> = xi_parts.into_iter().zip(roll_parts).collect();
        let kin = &self.kin;
        let xr = &self.xr;
        let nl = &self.nlist;
        let mats = &self.materials;
        let opts = self.params.contact;
        let walls = &self.walls;
        let kinematic = &self.kinematic;
        let prepared = prepared_walls(&self.walls, &self.kinematic);
        let prepared = &prepared;
        let old_store = &self.wall_contacts;
        let cand_start = &self.wall_cand_start;
        let cand = &self.wall_cand;
        type Part<'p> = (
            (
                (((std::ops::Range<usize>, PairSink<'p>), (&'p mut [Vec3], &'p mut [Vec3])), &'p mut [(Vec3, Vec3)]),
                &'p mut [u32],
            ),
            WallPart,
        );
        let work = |(((((range, mut out), (hist, roll)), acc), cost), spare): Part<'_>| {
            let base = nl.row_start[range.start] as usize;
            let mut pair_contacts = 0usize;
            // The touching pairs go through the batched law (`contact::batch`) in list order; each
            // batch's forces are scattered back and summed per row in that order, as one pair at a
            // time would.
            let mut batch = BATCH.take().unwrap_or_default();
            let flush = |batch: &mut PairBatch,
                         out: &mut PairSink<'_>,
                         hist: &mut [Vec3],
                         roll: &mut [Vec3],
                         acc: &mut [(Vec3, Vec3)]| {
                batch.evaluate(&opts, dt, roll);
                for l in 0..batch.len() {
                    let (row, slot) = (batch.row[l] as usize, batch.slot[l] as usize);
                    let f = add_first_side(&mut acc[row], batch, l);
                    hist[slot] = batch.xi(l);
                    out.set(slot, nl.cols[base + slot] as usize, f, batch.torque_j(l));
                }
                batch.clear();
            };
            // The scan's operands as locals (the list's columns, the sphere's centre and radius from
            // `xr`, the same bits as `kin`), so that they stay in registers across the stores below.
            let cols: &[u32] = &nl.cols;
            for i in range.clone() {
                let ki = &kin[i];
                let [xi, yi, zi, ri] = xr[i];
                let row = i - range.start;
                acc[row] = (Vec3::zeros(), Vec3::zeros());
                let pairs = nl.row(i);
                cost[row] = 1 + pairs.len() as u32;
                for k in pairs {
                    let j = cols[k] as usize;
                    let pj = &xr[j];
                    let d = Vec3::new(xi - pj[0], yi - pj[1], zi - pj[2]);
                    let dist2 = d.norm_squared();
                    let rs = ri + pj[3];
                    let slot = k - base;
                    if dist2 >= rs * rs {
                        // Only a contact that just opened needs clearing.
                        if out.clear(slot) {
                            hist[slot] = Vec3::zeros();
                            if let Some(r) = roll.get_mut(slot) {
                                *r = Vec3::zeros();
                            }
                        }
                        continue;
                    }
                    let kj = &kin[j];
                    pair_contacts += 1;
                    cost[row] += 3;
                    let (key, k) = mats.constants_keyed(ki.mat, kj.mat);
                    batch.push(
                        row as u32,
                        slot as u32,
                        &d,
                        PairSide { v: &ki.v, w: &ki.w, arm: &ki.arm, r: ki.r, m: ki.m },
                        PairSide { v: &kj.v, w: &kj.w, arm: &kj.arm, r: kj.r, m: kj.m },
                        &hist[slot],
                        key,
                        k,
                    );
                    if batch.is_full() {
                        flush(&mut batch, &mut out, hist, roll, acc);
                    }
                }
            }
            flush(&mut batch, &mut out, hist, roll, acc);
            // Walls, sphere by sphere: each contact found, its history carried, then its law run in
            // the same batches (the geometry given), and forces summed per sphere in the order found.
            let WallPart { mut start, contacts: mut wc, .. } = spare;
            start.clear();
            start.reserve(range.len() + 1);
            start.push(0u32);
            // Sized from last step's count in this range: no regrowth in the common case.
            let expect = old_store.count_in(range.clone());
            wc.clear();
            wc.reserve(expect + expect / 4 + 4);
            let mut hits = Vec::new();
            let mut scratch = Vec::new();
            let mut mesh_out = Vec::new();
            // The `epsd` rolling torques of the batch's wall contacts, by lane (that law reads and
            // writes them there).
            let mut wroll = [Vec3::zeros(); LANES];
            let wall_flush =
                |batch: &mut PairBatch, wroll: &mut [Vec3; LANES], wc: &mut [WallContact], acc: &mut [(Vec3, Vec3)]| {
                    batch.evaluate_given(&opts, dt, wroll);
                    for l in 0..batch.len() {
                        let (row, slot) = (batch.row[l] as usize, batch.slot[l] as usize);
                        let f = add_first_side(&mut acc[row], batch, l);
                        let c = &mut wc[slot];
                        c.force = f;
                        c.wall_torque = batch.roll_j(l, &opts);
                        c.hist.xi = batch.xi(l);
                        c.hist.roll = wroll[l];
                    }
                    batch.clear();
                };
            for i in range.clone() {
                let cands = &cand[cand_start[i] as usize..cand_start[i + 1] as usize];
                if cands.is_empty() {
                    start.push(wc.len() as u32);
                    continue;
                }
                let s = &kin[i];
                let row = i - range.start;
                let before = wc.len();
                let old = old_store.of_sphere(i);
                let mut used = [false; 16];
                // One contact found: its history carried from the old contact with this wall whose
                // normal is closest, and its law queued.
                macro_rules! wall_contact {
                    ($wi:expr, $hit:expr) => {{
                        let (wi, hit): (usize, &WallHit) = ($wi, $hit);
                        let wall = &walls[wi];
                        let mut best: Option<usize> = None;
                        let mut best_dot = 0.5;
                        for (k, oc) in old.iter().enumerate() {
                            if oc.wall as usize == wi && !used.get(k).copied().unwrap_or(false) {
                                let d = oc.normal.dot(&hit.normal);
                                if d > best_dot {
                                    best_dot = d;
                                    best = Some(k);
                                }
                            }
                        }
                        let hist = match best {
                            Some(k) => {
                                if k < used.len() {
                                    used[k] = true;
                                }
                                old[k].hist
                            }
                            None => ContactHistory::default(),
                        };
                        let kb: &KinematicBody = &kinematic[wall.body];
                        let c_off = hit.point - s.x;
                        let vi = s.v + s.w.cross(&c_off);
                        let vw = kb.point_velocity(&hit.point);
                        let arm = s.arm + c_off;
                        let l = batch.len();
                        wroll[l] = hist.roll;
                        let (key, k) = mats.constants_keyed(s.mat, wall.material);
                        batch.push_given(
                            row as u32,
                            wc.len() as u32,
                            &hit.normal,
                            hit.overlap,
                            s.r,
                            s.m,
                            &(vi - vw),
                            &s.w,
                            &kb.omega,
                            &arm,
                            &hist.xi,
                            key,
                            k,
                        );
                        wc.push(WallContact {
                            sphere: i as u32,
                            wall: wi as u32,
                            point: hit.point,
                            normal: hit.normal,
                            overlap: hit.overlap,
                            force: Vec3::zeros(),
                            wall_torque: Vec3::zeros(),
                            hist,
                        });
                        if batch.is_full() {
                            wall_flush(&mut batch, &mut wroll, &mut wc, acc);
                        }
                    }};
                }
                for &wi in cands {
                    let wi = wi as usize;
                    // A plane's one contact stays in registers; other shapes list theirs.
                    if let Prepared::Plane { point, normal } = &prepared[wi] {
                        if let Some(hit) = plane_contact(point, normal, &s.x, s.r) {
                            wall_contact!(wi, &hit);
                        }
                        continue;
                    }
                    hits.clear();
                    prepared[wi].sphere_contacts(&s.x, s.r, &mut scratch, &mut mesh_out, &mut hits);
                    for hit in &hits {
                        wall_contact!(wi, hit);
                    }
                }
                start.push(wc.len() as u32);
                cost[row] += 3 * (wc.len() - before) as u32;
            }
            wall_flush(&mut batch, &mut wroll, &mut wc, acc);
            BATCH.set(Some(batch));
            // The part's work in the units its split balances, summed here in parallel.
            let work: u64 = cost.iter().map(|&c| u64::from(c)).sum();
            (pair_contacts, work as Real, WallPart { first: range.start, start, contacts: wc })
        };
        self.sphere_acc.resize(n, (Vec3::zeros(), Vec3::zeros()));
        let sphere_bounds: Vec<usize> = std::iter::once(0).chain(ranges.iter().map(|r| r.end)).collect();
        let acc_parts = split_at_bounds(&mut self.sphere_acc, &sphere_bounds);
        self.row_cost.resize(n, 1);
        let cost_parts = split_at_bounds(&mut self.row_cost, &sphere_bounds);
        let mut spares = std::mem::take(&mut self.wall_spare);
        spares.resize_with(ranges.len(), WallPart::default);
        let items: Vec<_> =
            ranges.into_iter().zip(out_parts).zip(hist_parts).zip(acc_parts).zip(cost_parts).zip(spares).collect();
        let results = map_parts_timed(active(&self.team, self.alone), items, work);
        let mut pair_contacts = 0;
        let mut parts = Vec::with_capacity(results.len());
        let mut work = Vec::with_capacity(results.len());
        let mut times = Vec::with_capacity(results.len());
        for ((pc, w, part), t) in results {
            pair_contacts += pc;
            parts.push(part);
            work.push(w);
            times.push(t);
        }
        self.record_part_times(true, &work, &times);
        self.route = Some(route);
        self.reports_ready = reports;
        self.wall_spare = std::mem::replace(&mut self.wall_contacts, WallStore { parts }).parts;
        self.stats = StepStats {
            listed_pairs: self.nlist.len(),
            pair_contacts,
            wall_contacts: self.wall_contacts.len(),
            wall_candidates: self.wall_cand.len(),
            list_builds: self.nlist.builds,
        };
    }

    /// Phase C: per-body force and torque sums in a fixed order, then the second half of the
    /// integration.
    ///
    /// Returns whether some body's centre lies outside the domain (if one is set) after the step: each
    /// thread checks its own bodies, whose lines it holds, instead of the caller reading them all.
    fn phase_c(&mut self, dt: Real, integrate: bool) -> bool {
        let verlet = self.params.integrator == Integrator::VelocityVerlet;
        let sphere_orientation = self.params.sphere_orientation;
        let g = self.gravity();
        let bounds = self.body_partition(false);
        let sphere_bounds = self.sphere_bounds(&bounds);
        let nl = &self.nlist;
        let trans_bounds: Vec<usize> = sphere_bounds.iter().map(|&s| nl.trans_start[s] as usize).collect();
        let parts: Vec<_> = split_at_bounds(&mut self.bodies, &bounds)
            .into_iter()
            .zip(split_at_bounds(&mut self.sphere_jacc, &sphere_bounds))
            .zip(split_at_bounds(&mut self.pair_shares, &trans_bounds))
            .zip(sphere_bounds.iter().zip(&trans_bounds))
            .collect();
        let acc = &self.sphere_acc;
        let route = self.route.take().expect("phase B ran");
        let route = &route;
        let reports = self.contact_reports;
        let domain = self.params.domain;
        // A part: its bodies, its spheres' direct sums and their shares in the array, and where both
        // start (sphere, transposed pair).
        type Part<'p> = (((&'p mut [Body], &'p mut [(Vec3, Vec3)]), &'p mut [JShare]), (&'p usize, &'p usize));
        let work = |(((bodies, jacc), shares), (&s0, &t0)): Part<'_>| {
            let mut outside = false;
            // The part's spheres whose shares went through the array (none with one thread), in order.
            let array = route.array_ranges(s0..s0 + jacc.len());
            let mut next = array.iter().peekable();
            for b in bodies.iter_mut() {
                let mut f = Vec3::zeros();
                let mut t = Vec3::zeros();
                for s in b.first as usize..(b.first + b.count) as usize {
                    // The pairs where s is second (summed from zero in ascending order of the first
                    // sphere, here or in phase B), then its own row and walls (summed in phase B).
                    let (mut jf, mut jt) = (Vec3::zeros(), Vec3::zeros());
                    while next.peek().is_some_and(|r| r.end <= s) {
                        next.next();
                    }
                    if next.peek().is_some_and(|r| r.start <= s) {
                        let mine = &mut shares[nl.trans_start[s] as usize - t0..nl.trans_start[s + 1] as usize - t0];
                        // (A pair not touching has a zero share.)
                        for o in mine.iter() {
                            jf -= o.f;
                            jt += o.tj;
                        }
                        if !reports {
                            mine.fill(JShare::default());
                        }
                    } else {
                        (jf, jt) = std::mem::take(&mut jacc[s - s0]);
                    }
                    f += jf + acc[s].0;
                    t += jt + acc[s].1;
                }
                let force = f + g * b.mass;
                b.force = force;
                b.torque = t;
                if !integrate {
                    continue;
                }
                // Locals, stored once (see phase A).
                let (mut v, mut l) = (b.v, b.l);
                if verlet {
                    v += force * (0.5 * dt * b.inv_mass);
                    l += t * (0.5 * dt);
                } else {
                    v += force * (dt * b.inv_mass);
                    l += t * dt;
                    b.x += v * dt;
                    if b.rotates(sphere_orientation) {
                        b.q = crate::dynamics::rotate_body(&b.q, &b.inv_inertia, &l, dt, b.isotropic);
                    }
                }
                b.w = omega_of(b, &b.q, &l);
                (b.v, b.l) = (v, l);
                outside |= domain.is_some_and(|d| !d.contains(&b.x));
            }
            outside
        };
        let (outside, times): (Vec<bool>, Vec<Real>) =
            map_parts_timed(active(&self.team, self.alone), parts, work).into_iter().unzip();
        self.record_part_times(false, &sphere_counts(&sphere_bounds), &times);
        outside.into_iter().any(|o| o)
    }

    /// The bodies split into one contiguous part per thread: balanced by spheres plus listed pairs for
    /// the contact phase (`by_pairs`), by spheres for the integration phases, each weighted by the
    /// threads' measured speed in that phase ([`PartBalance`]). (One split for all phases would keep
    /// more data in each core's cache, but the half list gives early spheres more pairs, so that split
    /// leaves the integration phases unbalanced, which measured slower.)
    fn body_partition(&mut self, by_pairs: bool) -> Vec<usize> {
        let key = (self.threads(), self.bodies.len(), self.kin.len(), self.nlist.builds, self.nlist.len());
        // The split follows the measured costs and speeds, refreshed every 16 steps.
        if self.parts_key != Some(key) || (by_pairs && self.steps.is_multiple_of(16)) {
            for b in &mut self.balance {
                b.update();
            }
            self.parts_cache = [self.compute_partition(false), self.compute_partition(true)];
            self.parts_key = Some(key);
        }
        self.parts_cache[by_pairs as usize].clone()
    }

    fn compute_partition(&self, by_pairs: bool) -> Vec<usize> {
        let nb = self.bodies.len();
        // Parts by bodies: measured on the filling device (fewer than 256 billets, so not sorted in
        // space, whose neighbours then lie in both parts), splitting fewer than 128 billets in two was
        // no faster than one thread (22 against 20 µs a step).
        let parts = (nb / self.grain.max(1)).clamp(1, self.threads());
        let shares = self.balance[by_pairs as usize].shares(parts);
        let bodies = &self.bodies;
        let nk = self.kin.len();
        let first = |b: usize| if b < nb { bodies[b].first as usize } else { nk };
        let ranges = if by_pairs && self.row_cost.len() == self.kin.len() && parts > 1 {
            let mut prefix = Vec::with_capacity(self.kin.len() + 1);
            prefix.push(0usize);
            for &c in &self.row_cost {
                prefix.push(prefix.last().unwrap() + c as usize);
            }
            shared_chunks(nb, &shares, |b| prefix[first(b)])
        } else if by_pairs && self.nlist.row_start.len() == self.kin.len() + 1 {
            let rs = &self.nlist.row_start;
            shared_chunks(nb, &shares, |b| rs[first(b)] as usize + 2 * first(b))
        } else {
            shared_chunks(nb, &shares, first)
        };
        std::iter::once(0).chain(ranges.iter().map(|r| r.end)).collect()
    }

    /// Adds a phase's per-part work (in the units its partition balances: spheres, or the contact
    /// costs for the contact phase, `by_pairs`) and times (s) to the balance of that partition.
    fn record_part_times(&mut self, by_pairs: bool, work: &[Real], times: &[Real]) {
        if times.len() >= 2 {
            self.balance[by_pairs as usize].record(work, times);
        }
    }

    /// First sphere of each body bound.
    fn sphere_bounds(&self, body_bounds: &[usize]) -> Vec<usize> {
        body_bounds
            .iter()
            .map(|&b| if b < self.bodies.len() { self.bodies[b].first as usize } else { self.kin.len() })
            .collect()
    }

    /// Threads of the current team (1 without one, or while the step runs alone).
    fn threads(&self) -> usize {
        active(&self.team, self.alone).map_or(1, Team::size)
    }

    /// Makes the team match the thread count of the current rayon pool (the caller's choice, e.g.
    /// `ThreadPool::install`); one thread means no team.
    fn ensure_team(&mut self) {
        let want = rayon::current_num_threads().max(1);
        if want == 1 {
            self.team = None;
        } else if self.team.as_ref().map(Team::size) != Some(want) {
            self.team = Some(Team::new(want));
        }
    }

    fn compute_kinematic_loads(&self) -> Vec<(Vec3, Vec3)> {
        let mut loads = vec![(Vec3::zeros(), Vec3::zeros()); self.kinematic.len()];
        for c in self.wall_contacts.iter() {
            let w = &self.walls[c.wall as usize];
            let x = self.load_ref.get(w.body).copied().unwrap_or(self.kinematic[w.body].position);
            let f = -c.force;
            let load = &mut loads[w.body];
            load.0 += f;
            load.1 += (c.point - x).cross(&f) + c.wall_torque;
        }
        loads
    }

    /// Removes every body for which `remove` returns true, keeping the order of the others and the
    /// contact histories between them. Returns the removed bodies' last states.
    pub fn remove_bodies_where(&mut self, mut remove: impl FnMut(&BodyState) -> bool) -> Vec<BodyState> {
        let states: Vec<BodyState> = (0..self.bodies.len()).map(|k| self.body_state_at(k)).collect();
        let keep: Vec<bool> = states.iter().map(|s| !remove(s)).collect();
        if keep.iter().all(|&k| k) {
            return Vec::new();
        }
        // The last step's loads include the contacts of the bodies about to go: fix them now.
        self.kin_loads.get_or_init(|| self.compute_kinematic_loads());
        let removed: Vec<BodyState> = states.iter().zip(&keep).filter(|(_, k)| !**k).map(|(s, _)| *s).collect();
        let kept: Vec<usize> = (0..keep.len()).filter(|&k| keep[k]).collect();
        self.reorder_bodies(kept.into_iter());
        self.needs_rebuild = true;
        removed
    }

    /// Removes the bodies whose centre left the domain (phase C found some).
    fn remove_outside(&mut self, obs: &mut dyn Observer) {
        if let Some(domain) = self.params.domain {
            let removed = self.remove_bodies_where(|s| !domain.contains(&s.position));
            if !removed.is_empty() {
                obs.bodies_removed(self.time, &removed);
            }
        }
    }

    fn run_factories(&mut self, obs: &mut dyn Observer) {
        if self.factories.is_empty() {
            return;
        }
        let mut factories = std::mem::take(&mut self.factories);
        let mut ids = Vec::new();
        for f in &mut factories {
            let _ = f.insert_due(self, &mut ids);
        }
        self.factories = factories;
        if !ids.is_empty() {
            obs.bodies_inserted(self.time, &ids);
        }
    }

    /// Smallest clearance (m) between a candidate sphere (centre `c`, radius `r`) and every existing
    /// sphere and wall; negative when it would overlap.
    pub fn clearance(&self, c: &Vec3, r: Real) -> Real {
        let mut m = Real::INFINITY;
        for s in &self.kin {
            m = m.min((s.x - c).norm() - s.r - r);
        }
        for w in &self.walls {
            let k = &self.kinematic[w.body];
            let pose = Pose { position: k.position, orientation: k.orientation };
            m = m.min(w.clearance(&pose, c, r));
        }
        m
    }

    /// Keeps every touching pair's force for [`StepView::contacts`](super::StepView::contacts) from the
    /// next step on (off by default: phase B then sums most pairs' shares for their second sphere
    /// directly, without keeping them per pair). The results are the same bits either way.
    pub fn set_contact_reports(&mut self, on: bool) {
        if self.contact_reports && !on {
            // Phase C zeroes only the shares it routes through the array: start from zero.
            self.pair_shares.fill(JShare::default());
        }
        self.contact_reports = on;
    }

    /// Every active contact after the last step, or `None` while contact reports are off (or no
    /// step ran since they were turned on).
    pub(crate) fn contact_reports(&self) -> Option<Vec<ContactReport>> {
        if !self.contact_reports || !self.reports_ready {
            return None;
        }
        let mut v = Vec::new();
        for i in 0..self.kin.len() {
            for k in self.nlist.row(i) {
                if !self.pair_active[k] {
                    continue;
                }
                let o = &self.pair_shares[self.nlist.transpose().positions()[k] as usize];
                let (a, b) = (&self.kin[i], &self.kin[self.nlist.cols[k] as usize]);
                let d = a.x - b.x;
                let dist = d.norm();
                let n = d / dist;
                let delta = a.r + b.r - dist;
                v.push(ContactReport {
                    kind: ContactKind::Pair {
                        body_i: self.bodies[a.body as usize].id,
                        body_j: self.bodies[b.body as usize].id,
                    },
                    point: a.x - n * (a.r - 0.5 * delta),
                    normal: n,
                    overlap: delta,
                    force: o.f,
                });
            }
        }
        for c in self.wall_contacts.iter() {
            v.push(ContactReport {
                kind: ContactKind::Wall {
                    body: self.bodies[self.kin[c.sphere as usize].body as usize].id,
                    wall: c.wall as usize,
                },
                point: c.point,
                normal: c.normal,
                overlap: c.overlap,
                force: c.force,
            });
        }
        Some(v)
    }

    /// Hash of the full dynamic state (positions, velocities, orientations, angular momenta, contact
    /// histories) as raw bits: equal hashes mean bitwise-identical states.
    pub fn state_hash(&self) -> u64 {
        // FNV-1a over the bit patterns, in body order.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |x: Real| {
            for b in x.to_bits().to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for b in &self.bodies {
            for v in [b.x, b.v, b.l, b.w, b.force, b.torque] {
                v.iter().for_each(|&x| eat(x));
            }
            b.q.coords.iter().for_each(|&x| eat(x));
        }
        for xi in &self.pair_xi {
            xi.iter().for_each(|&x| eat(x));
        }
        for c in self.wall_contacts.iter() {
            c.hist.xi.iter().for_each(|&x| eat(x));
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::BenchCase;

    /// Splits the next step's work between two threads by hand: the first part gets the share `s`
    /// of the integration phases and `1 - s` of the contact phase.
    fn split_by_hand(w: &mut DemWorld, s: Real) {
        let fixed = |s: Real| PartBalance { share: vec![s, 1.0 - s], ..Default::default() };
        w.balance = [fixed(s), fixed(1.0 - s)];
        w.parts_key = None;
    }

    /// The work is split by the threads' measured speeds, so the split changes from run to run; the
    /// results must not. Here the shares are skewed by hand, differently every step (15–85 % to the
    /// first part, the phases the other way round), and two threads still give one thread's state bit
    /// for bit.
    #[test]
    fn any_split_of_the_work_gives_the_same_bits() {
        let run = |threads: usize, skew: bool| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut w = BenchCase::Clump200.build(3);
                w.set_parallel_grain(16);
                w.set_adaptive_threads(false);
                for k in 0..3_000u64 {
                    if skew {
                        split_by_hand(&mut w, 0.15 + 0.7 * ((k * 37 % 100) as Real / 100.0));
                    }
                    w.step();
                }
                assert!(w.stats().pair_contacts > 0);
                w.state_hash()
            })
        };
        let one = run(1, false);
        assert_eq!(run(2, true), one);
        assert_eq!(run(2, false), one);
        // Switching between one thread and the team mid-run (as the adaptive choice does) changes
        // nothing either.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let switched = pool.install(|| {
            let mut w = BenchCase::Clump200.build(3);
            w.set_parallel_grain(16);
            for k in 0..3_000u64 {
                w.choice.force((k / 7) % 3 == 1);
                w.step();
            }
            assert!(w.team_steps() > 1500 && w.team_steps() < 2500, "{} team steps", w.team_steps());
            w.state_hash()
        });
        assert_eq!(switched, one);
    }

    /// Keeping every pair's force for the contact reports (all shares through the array) or not (most
    /// summed directly in phase B) gives the same bits at one and two threads on any split, and the
    /// reports account for every body's contact force.
    #[test]
    fn contact_reports_change_no_bit_and_account_for_every_force() {
        let run = |threads: usize, reports: fn(u64) -> bool| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut w = BenchCase::Box600.build(5);
                w.set_parallel_grain(16);
                w.set_adaptive_threads(false);
                let mut checked = 0;
                for k in 0..2_000u64 {
                    if threads > 1 {
                        split_by_hand(&mut w, 0.2 + 0.6 * ((k * 53 % 100) as Real / 100.0));
                    }
                    w.set_contact_reports(reports(k));
                    w.step();
                    let Some(list) = w.contact_reports() else {
                        assert!(!reports(k), "step {k}: reports on but none kept");
                        continue;
                    };
                    let st = w.stats();
                    assert_eq!(list.len(), st.pair_contacts + st.wall_contacts);
                    let mut sum: std::collections::HashMap<BodyId, Vec3> = Default::default();
                    for c in &list {
                        match c.kind {
                            ContactKind::Pair { body_i, body_j } => {
                                *sum.entry(body_i).or_insert_with(Vec3::zeros) += c.force;
                                *sum.entry(body_j).or_insert_with(Vec3::zeros) -= c.force;
                            }
                            ContactKind::Wall { body, .. } => *sum.entry(body).or_insert_with(Vec3::zeros) += c.force,
                        }
                    }
                    for b in (0..w.body_count()).map(|k| w.body_state_at(k)) {
                        let got = sum.get(&b.id).copied().unwrap_or_else(Vec3::zeros);
                        let scale = 1e-9 * (1.0 + b.contact_force.norm());
                        assert!(
                            (got - b.contact_force).norm() <= scale,
                            "step {k}: {got:?} against {:?}",
                            b.contact_force
                        );
                    }
                    checked += 1;
                }
                assert!(checked > 0 || !(0..2_000).any(reports));
                w.state_hash()
            })
        };
        let never: fn(u64) -> bool = |_| false;
        let one = run(1, never);
        assert_eq!(run(1, |k| k % 10 < 5), one);
        assert_eq!(run(2, never), one);
        assert_eq!(run(2, |k| k % 7 < 3), one);
    }
}
