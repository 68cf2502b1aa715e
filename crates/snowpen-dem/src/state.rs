//! The caller-owned simulation state: clumps, member spheres, walls, probe, contacts, energy
//! budget and event log. Everything needed to continue a run bit for bit lives here (the
//! [`crate::Solver`] only holds scratch buffers), so a serialised `State` is a checkpoint.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::DemError;
use crate::geometry::{Probe, Wall};
use crate::periodic::{Imager, PeriodicCell};
pub use crate::spec::{BondSpec, ClumpSpec};

/// Version of the checkpoint file layout written by [`State::save_checkpoint`]. Version 1 was
/// the bare `State` JSON (still read); version 2 wraps it with this number. Bump when a field of
/// the serialised `State` changes meaning or layout, and say in [`State::load_checkpoint`] how
/// the older version is read or why it is refused.
pub const CHECKPOINT_FORMAT_VERSION: u32 = 2;

/// 3-vector of f64 used throughout.
pub type V3 = Vector3<f64>;

/// Rigid clumps (structure of arrays, one entry per clump).
///
/// Velocities and angular momenta are leap-frog half-step values: before a step they belong
/// to t − dt/2, after it to t + dt/2. Positions and orientations belong to t.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Clumps {
    /// Mass [kg].
    pub mass_kg: Vec<f64>,
    /// Principal moments of inertia about the centre of mass [kg m²] (body frame axes).
    pub principal_inertia_kg_m2: Vec<V3>,
    /// Centre of mass [m].
    pub position_m: Vec<V3>,
    /// Orientation: rotation from the body (principal) frame to the world frame.
    pub orientation: Vec<UnitQuaternion<f64>>,
    /// Centre-of-mass velocity [m s⁻¹].
    pub velocity_m_s: Vec<V3>,
    /// Angular momentum about the centre of mass, world frame [kg m² s⁻¹].
    pub angular_momentum_kg_m2_s: Vec<V3>,
    /// Angular velocity, world frame [rad s⁻¹].
    pub angular_velocity_rad_s: Vec<V3>,
    /// Kinematic clumps move at their prescribed (constant) velocity and angular velocity;
    /// contact forces on them are recorded in `force_n`/`torque_n_m` but do not move them.
    pub kinematic: Vec<bool>,
    /// Member spheres of clump c are `first_sphere[c] .. first_sphere[c+1]` (length n + 1).
    pub first_sphere: Vec<u32>,
    /// Resultant contact force on the clump at the last step (gravity excluded) [N].
    pub force_n: Vec<V3>,
    /// Resultant contact torque about the centre of mass at the last step [N m].
    pub torque_n_m: Vec<V3>,
    /// Mass scaling: inertial over true mass (≥ 1; empty = all 1). `mass_kg` and
    /// `principal_inertia_kg_m2` hold the scaled values; gravity acts on the true mass
    /// `mass_kg / mass_scale` (see `DemParams::mass_scaling_time_step_s`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mass_scale: Vec<f64>,
}

impl Clumps {
    /// Number of clumps.
    pub fn len(&self) -> usize {
        self.mass_kg.len()
    }
    /// True if there is no clump.
    pub fn is_empty(&self) -> bool {
        self.mass_kg.is_empty()
    }
}

/// Member spheres (structure of arrays), grouped contiguously by clump.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Spheres {
    /// Clump index of each sphere.
    pub clump: Vec<u32>,
    /// Centre in the clump's body frame, relative to its centre of mass [m].
    pub offset_body_m: Vec<V3>,
    /// Radius [m].
    pub radius_m: Vec<f64>,
    /// World position of the centre at time t [m] (derived from the clump pose).
    pub position_m: Vec<V3>,
    /// World velocity of the centre (half step, like the clump's) [m s⁻¹].
    pub velocity_m_s: Vec<V3>,
}

impl Spheres {
    /// Number of spheres.
    pub fn len(&self) -> usize {
        self.radius_m.len()
    }
    /// True if there is no sphere.
    pub fn is_empty(&self) -> bool {
        self.radius_m.is_empty()
    }
}

/// Contact flag: the interaction is real (forces are computed). Candidates without it are
/// Verlet-list neighbours that do not touch yet.
pub const FLAG_ACTIVE: u8 = 1;
/// Contact flag: the interaction carries an intact cohesive bond.
pub const FLAG_BONDED: u8 = 2;

/// Persistent state of one contact (history variables of the law).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ContactState {
    /// [`FLAG_ACTIVE`] | [`FLAG_BONDED`].
    pub flags: u8,
    /// Reference normal displacement u_n^p [m]: Fn = kn (u_n − u_n^p). Bonds start force-free
    /// with u_n^p = u_n at creation (negative for a gap).
    pub reference_overlap_m: f64,
    /// Contact normal at the last evaluation (from body 1 to body 2).
    pub normal: [f64; 3],
    /// Shear force on body 2, world frame [N] (rotated with the contact frame).
    pub shear_force_n: [f64; 3],
    /// Normal (tensile) strength a_n [N] (0 unless bonded).
    pub normal_strength_n: f64,
    /// Shear strength a_s [N] (0 unless bonded).
    pub shear_strength_n: f64,
}

/// Result of the last evaluation of one contact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ContactOutput {
    /// Total force on body 2 (= minus the force on body 1) [N]: Fn·n + Fs.
    pub force_n: [f64; 3],
    /// Normal overlap u_n = R1 + R2 − distance (sphere pair) or R − distance (boundary) [m].
    pub overlap_m: f64,
    /// n × force [N]: the torque on sphere k about its centre is −(R_k − u_n/2)·(n × F), so the
    /// accumulation needs neither the normal nor a cross product.
    pub normal_cross_force_n: [f64; 3],
}

/// A list of contacts sorted by (body 1, body 2). For sphere pairs body 1 < body 2 are sphere
/// indices; for boundary contacts body 1 is the sphere and body 2 the kinematic body
/// ([`BoundaryBody::code`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ContactList {
    /// Body 1 of each contact.
    pub body1: Vec<u32>,
    /// Body 2 of each contact.
    pub body2: Vec<u32>,
    /// History variables.
    pub state: Vec<ContactState>,
    /// Last evaluation.
    pub output: Vec<ContactOutput>,
    /// Bending + twisting moment on body 2 of intact bonds, world frame [N m] (incremental
    /// Yade moment law; zero unless [`crate::DemParams::moment_law`] is on).
    #[serde(default)]
    pub moment_n_m: Vec<[f64; 3]>,
}

impl ContactList {
    /// An empty list with room for `n` entries, exactly.
    pub(crate) fn with_capacity(n: usize) -> Self {
        Self {
            body1: Vec::with_capacity(n),
            body2: Vec::with_capacity(n),
            state: Vec::with_capacity(n),
            output: Vec::with_capacity(n),
            moment_n_m: Vec::with_capacity(n),
        }
    }
    /// Number of entries (active contacts and inactive candidates).
    pub fn len(&self) -> usize {
        self.body1.len()
    }
    /// True if empty.
    pub fn is_empty(&self) -> bool {
        self.body1.is_empty()
    }
    /// Number of active (touching or bonded) contacts.
    pub fn active_count(&self) -> usize {
        self.state
            .iter()
            .filter(|s| s.flags & FLAG_ACTIVE != 0)
            .count()
    }
    /// Number of intact bonds.
    pub fn bonded_count(&self) -> usize {
        self.state
            .iter()
            .filter(|s| s.flags & FLAG_BONDED != 0)
            .count()
    }
    /// Index of the entry for the pair (a, b) (order-insensitive for sphere pairs), if present.
    pub fn find(&self, a: u32, b: u32) -> Option<usize> {
        let key = (a.min(b), a.max(b));
        self.find_exact(key.0, key.1)
    }
    /// Index of the entry (body1, body2) exactly, if present.
    pub fn find_exact(&self, body1: u32, body2: u32) -> Option<usize> {
        // Binary search on the sorted (body1, body2) keys.
        let (mut lo, mut hi) = (0usize, self.len());
        while lo < hi {
            let mid = (lo + hi) / 2;
            let k = (self.body1[mid], self.body2[mid]);
            if k < (body1, body2) {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        (lo < self.len() && self.body1[lo] == body1 && self.body2[lo] == body2).then_some(lo)
    }
    pub(crate) fn push(
        &mut self,
        b1: u32,
        b2: u32,
        s: ContactState,
        o: ContactOutput,
        m: [f64; 3],
    ) {
        self.body1.push(b1);
        self.body2.push(b2);
        self.state.push(s);
        self.output.push(o);
        self.moment_n_m.push(m);
    }
    /// Moment of entry k (zero if the list predates moments).
    pub(crate) fn moment(&self, k: usize) -> [f64; 3] {
        self.moment_n_m.get(k).copied().unwrap_or([0.0; 3])
    }
}

/// A kinematic body a sphere can touch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoundaryBody {
    /// Wall number k of [`State::walls`].
    Wall(u32),
    /// The probe.
    Probe,
}

impl BoundaryBody {
    /// Code used as body 2 in [`State::boundary_contacts`]: walls 0..n, probe = u32::MAX.
    pub fn code(self) -> u32 {
        match self {
            BoundaryBody::Wall(k) => k,
            BoundaryBody::Probe => u32::MAX,
        }
    }
    /// Inverse of [`BoundaryBody::code`].
    pub fn from_code(c: u32) -> Self {
        if c == u32::MAX {
            BoundaryBody::Probe
        } else {
            BoundaryBody::Wall(c)
        }
    }
}

/// How a bond broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BreakMode {
    /// Tensile normal force exceeded the normal strength (−Fn > a_n).
    Tension,
    /// Shear force exceeded a_s + Fn·tan φ.
    Shear,
}

/// One bond rupture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BondBreak {
    /// Simulated time [s].
    pub time_s: f64,
    /// Step number.
    pub step: u64,
    /// First sphere (smaller index).
    pub sphere_a: u32,
    /// Second sphere.
    pub sphere_b: u32,
    /// Mode.
    pub mode: BreakMode,
    /// Normal force at rupture (positive in compression) [N].
    pub normal_force_n: f64,
    /// Magnitude of the (trial) shear force at rupture [N].
    pub shear_force_n: f64,
}

/// Energy budget [J], accumulated since the start of the run. At any time
/// kinetic + elastic + dissipated ≈ initial + inputs ([`EnergyBudget::residual_j`] is constant
/// up to O(dt²) for the leap-frog scheme).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct EnergyBudget {
    /// Kinetic energy of the dynamic clumps (translation + rotation) at time t (on-step estimate
    /// from the mean of the two half-step velocities) [J].
    pub kinetic_j: f64,
    /// Elastic energy stored in active contacts ½Fn²/kn + ½|Fs|²/ks at time t [J].
    pub elastic_j: f64,
    /// Dissipated by Coulomb sliding (Yade: (F_trial − F_s)·F_s/ks) [J].
    pub friction_dissipated_j: f64,
    /// Dissipated by Cundall damping (work of the damping forces and torques) [J].
    pub damping_dissipated_j: f64,
    /// Elastic energy released when contacts were deleted (bond ruptures, separations) [J].
    pub released_at_deletion_j: f64,
    /// Work of gravity on the dynamic clumps [J].
    pub gravity_work_j: f64,
    /// Work done by the probe on the spheres [J].
    pub probe_work_j: f64,
    /// Work done by moving walls on the spheres [J].
    pub wall_work_j: f64,
    /// Work done by kinematic clumps on the other bodies [J].
    pub kinematic_work_j: f64,
    /// Value of the residual at step 0 (set by the first step) [J].
    pub initial_residual_j: f64,
    /// Kinetic energy of clumps when they were put to sleep (active zone; their remaining
    /// slow motion is stopped, counted here like a dissipation) [J].
    #[serde(default)]
    pub frozen_kinetic_j: f64,
}

impl EnergyBudget {
    /// kinetic + elastic + dissipated − inputs [J]; constant for a consistent run.
    pub fn residual_j(&self) -> f64 {
        self.kinetic_j
            + self.elastic_j
            + self.friction_dissipated_j
            + self.damping_dissipated_j
            + self.released_at_deletion_j
            - self.gravity_work_j
            - self.probe_work_j
            - self.wall_work_j
            - self.kinematic_work_j
            + self.frozen_kinetic_j
    }
    /// Sum of the work inputs (gravity, probe, walls, kinematic clumps) [J].
    pub fn input_work_j(&self) -> f64 {
        self.gravity_work_j + self.probe_work_j + self.wall_work_j + self.kinematic_work_j
    }
}

/// Broad-phase bookkeeping that must survive a restart (so a restarted run rebuilds its lists
/// at the same steps as an uninterrupted one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct VerletState {
    /// Sphere positions at the last sphere-pair list build [m].
    pub sphere_reference_m: Vec<V3>,
    /// Sphere positions at the last boundary list build [m].
    pub boundary_sphere_reference_m: Vec<V3>,
    /// Probe tip position at the last boundary list build [m].
    pub probe_reference_m: V3,
    /// Wall points at the last boundary list build [m].
    pub wall_reference_m: Vec<V3>,
    /// Skin distance [m] (0 until the first build).
    pub skin_m: f64,
    /// Number of sphere-pair list builds so far.
    pub pair_builds: u64,
    /// Number of boundary list builds so far.
    pub boundary_builds: u64,
    /// True when the lists must be rebuilt before the next force evaluation.
    pub dirty: bool,
    /// Stiffness level of the pair list (1 ..= [`crate::STIFFNESS_LEVELS`], 0 = not set):
    /// the critical step counts the candidates whose gap at the last build was at most
    /// 2 × level × skin / (2 × levels), valid while no sphere moved farther than level × skin /
    /// (2 × levels) since that build (see [`crate::Solver::critical_time_step`]).
    #[serde(default)]
    pub pair_level: u32,
    /// Stiffness level of the boundary list (same meaning; the reach is sphere motion plus
    /// probe/wall motion since the last boundary build).
    #[serde(default)]
    pub boundary_level: u32,
    /// Time-step checks at a level rise so far (those after a list build not counted).
    #[serde(default)]
    pub time_step_checks: u64,
    /// List builds made by a time-step check before their Verlet distance was reached.
    #[serde(default)]
    pub early_builds: u64,
    /// Per-clump weights of the critical-step bound (positive; empty = all 1): a contact
    /// between clumps i and j is charged 1 + wⱼ/wᵢ to clump i and 1 + wᵢ/wⱼ to j. Any positive
    /// weights give a valid bound; each check refines them by one damped power-iteration step
    /// (see [`crate::Solver::critical_time_step`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub step_bound_weights: Vec<f64>,
}

/// A change of the time step during a run (the estimate fell below the step in use).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeStepChange {
    /// Step count when the step was changed.
    pub step: u64,
    /// Simulated time [s].
    pub time_s: f64,
    /// Step before [s].
    pub from_s: f64,
    /// Step after [s].
    pub to_s: f64,
    /// The critical-step estimate that forced the change [s].
    pub critical_s: f64,
    /// The clump that set that estimate (state index).
    pub limiting_clump: Option<u32>,
    /// True if its rotational stiffness set it, false for translation.
    pub limited_by_rotation: bool,
}

/// The full, serialisable simulation state (a checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct State {
    /// Simulated time t [s].
    pub time_s: f64,
    /// Steps done.
    pub step_count: u64,
    /// Time step [s] (0 until the solver fixes it at the first step).
    pub time_step_s: f64,
    /// Clumps.
    pub clumps: Clumps,
    /// Member spheres.
    pub spheres: Spheres,
    /// Planar walls.
    pub walls: Vec<Wall>,
    /// Optional kinematic probe.
    pub probe: Option<Probe>,
    /// Sphere–sphere contacts and Verlet candidates, sorted by (i, j), i < j.
    pub contacts: ContactList,
    /// Sphere–wall / sphere–probe contacts and candidates, sorted by (sphere, body code).
    pub boundary_contacts: ContactList,
    /// Energy budget.
    pub energy: EnergyBudget,
    /// Bond ruptures in order of occurrence.
    pub bond_breaks: Vec<BondBreak>,
    /// Broad-phase bookkeeping.
    pub verlet: VerletState,
    /// Incremented whenever a contact list is rebuilt (lets the solver refresh its indices).
    pub contacts_generation: u64,
    /// Record the probe force every this many steps into `probe_log` (0 = off; set to 1 by
    /// [`State::set_probe`] when it is 0).
    pub probe_log_interval_steps: u64,
    /// Probe force history.
    pub probe_log: Vec<ProbeSample>,
    /// Sleeping clumps of the active zone (empty unless [`crate::DemParams::active_zone`]).
    #[serde(default)]
    pub sleep: SleepState,
    /// Lateral periodic cell (x and y), None (default) = no periodicity. Set it with
    /// [`State::set_periodic_cell`] before creating bonds. Absent from the JSON when None, so
    /// non-periodic checkpoints are unchanged and older checkpoints load.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub periodic: Option<PeriodicCell>,
    /// Time-step changes made by the solver during the run, in order (see
    /// [`crate::Solver::critical_time_step`]); absent from the JSON when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub time_step_changes: Vec<TimeStepChange>,
}

/// Active-zone bookkeeping (see [`crate::DemParams::active_zone`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct SleepState {
    /// Per clump: asleep (not integrated; its contacts with other sleepers are frozen).
    pub asleep: Vec<bool>,
    /// Per clump: consecutive calm steps so far.
    pub calm_steps: Vec<u32>,
    /// Clumps asleep after the last step.
    pub asleep_count: usize,
    /// Times a clump fell asleep, since the start.
    pub sleep_events: u64,
    /// Times a clump was woken, since the start.
    pub wake_events: u64,
    /// Member spheres moved by the integration, summed over the steps (spheres × steps without
    /// the zone).
    #[serde(default)]
    pub sphere_updates: u64,
}

/// One probe force sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProbeSample {
    /// Time t of the force evaluation [s].
    pub time_s: f64,
    /// Tip height z at that time [m].
    pub tip_z_m: f64,
    /// Force of the spheres on the probe [N].
    pub force_n: [f64; 3],
}

/// A wall must be parallel to the periodic directions x and y.
pub(crate) fn check_wall_periodic(w: &Wall, index: usize) -> Result<(), DemError> {
    let n = w.normal.normalize();
    if n.x.abs() > 1e-12 || n.y.abs() > 1e-12 {
        return Err(DemError::InvalidInput {
            what: "wall",
            index,
            problem: format!(
                "normal {:?} has an x or y component, but x and y are periodic: only walls normal to z are allowed with a periodic cell (remove the side walls)",
                [w.normal.x, w.normal.y, w.normal.z]
            ),
        });
    }
    Ok(())
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl State {
    /// An empty state.
    pub fn new() -> Self {
        Self::default()
    }

    /// Append a clump and its member spheres; returns the clump index. Body-frame offsets
    /// are computed from the given world positions, the centre of mass and the orientation.
    pub fn add_clump(&mut self, spec: &ClumpSpec) -> Result<u32, DemError> {
        let index = self.clumps.len();
        let err = |problem: String| DemError::InvalidInput {
            what: "clump",
            index,
            problem,
        };
        if !(spec.mass_kg.is_finite() && spec.mass_kg > 0.0) {
            return Err(err(format!("mass_kg must be > 0, found {}", spec.mass_kg)));
        }
        if !spec
            .principal_inertia_kg_m2
            .iter()
            .all(|i| i.is_finite() && *i > 0.0)
        {
            return Err(err(format!(
                "principal_inertia_kg_m2 must be > 0, found {:?}",
                spec.principal_inertia_kg_m2
            )));
        }
        let [i0, i1, i2] = spec.principal_inertia_kg_m2;
        let tol = 1e-9 * (i0 + i1 + i2);
        if i0 > i1 + i2 + tol || i1 > i0 + i2 + tol || i2 > i0 + i1 + tol {
            return Err(err(format!(
                "principal moments {:?} violate the triangle inequality (not a rigid body)",
                spec.principal_inertia_kg_m2
            )));
        }
        if !finite3(&spec.center_of_mass_m)
            || !finite3(&spec.velocity_m_s)
            || !finite3(&spec.angular_velocity_rad_s)
        {
            return Err(err("non-finite position or velocity".into()));
        }
        if spec.spheres.is_empty() {
            return Err(err("has no member sphere".into()));
        }
        if self.clumps.first_sphere.is_empty() {
            self.clumps.first_sphere.push(0);
        }
        let q = spec.orientation;
        let com = V3::from(spec.center_of_mass_m);
        let v = V3::from(spec.velocity_m_s);
        let w = V3::from(spec.angular_velocity_rad_s);
        for (k, (c, r)) in spec.spheres.iter().enumerate() {
            if !(finite3(c) && r.is_finite() && *r > 0.0) {
                return Err(DemError::InvalidInput {
                    what: "sphere",
                    index: self.spheres.len() + k,
                    problem: format!("centre {c:?} radius {r}: need finite centre and radius > 0"),
                });
            }
        }
        for (c, r) in &spec.spheres {
            let x = V3::from(*c);
            self.spheres.clump.push(index as u32);
            self.spheres
                .offset_body_m
                .push(q.inverse_transform_vector(&(x - com)));
            self.spheres.radius_m.push(*r);
            self.spheres.position_m.push(x);
            self.spheres.velocity_m_s.push(v + w.cross(&(x - com)));
        }
        let inertia = V3::from(spec.principal_inertia_kg_m2);
        let w_body = q.inverse_transform_vector(&w);
        let l = q.transform_vector(&inertia.component_mul(&w_body));
        self.clumps.mass_kg.push(spec.mass_kg);
        if !self.clumps.mass_scale.is_empty() {
            self.clumps.mass_scale.push(1.0);
        }
        self.clumps.principal_inertia_kg_m2.push(inertia);
        self.clumps.position_m.push(com);
        self.clumps.orientation.push(q);
        self.clumps.velocity_m_s.push(v);
        self.clumps.angular_momentum_kg_m2_s.push(l);
        self.clumps.angular_velocity_rad_s.push(w);
        self.clumps.kinematic.push(spec.kinematic);
        self.clumps.first_sphere.push(self.spheres.len() as u32);
        self.clumps.force_n.push(V3::zeros());
        self.clumps.torque_n_m.push(V3::zeros());
        self.verlet.dirty = true;
        Ok(index as u32)
    }

    /// Add a planar wall; returns its index. With a periodic cell the wall must be parallel to
    /// x and y (normal along ±z).
    pub fn add_wall(&mut self, wall: Wall) -> Result<u32, DemError> {
        let index = self.walls.len();
        wall.validate(index)?;
        let mut w = wall;
        w.normal = w.normal.normalize();
        if self.periodic.is_some() {
            check_wall_periodic(&w, index)?;
        }
        self.walls.push(w);
        self.verlet.dirty = true;
        Ok(index as u32)
    }

    /// Make the scene periodic along x and y with the given cell (replaces any previous cell).
    ///
    /// Refused if a wall is not parallel to x and y (its normal must be ±z: a side wall cannot
    /// coexist with periodicity in its direction) or if sphere pairs are already bonded (a bond's
    /// reference geometry uses the minimum image, so the cell must exist first). Whether the
    /// cell is long enough for the spheres, skin and probe is checked by
    /// [`crate::Solver::prepare`] (it must exceed 2·(2·R_max + skin) and
    /// 2·(probe base radius + R_max + skin) along both axes).
    pub fn set_periodic_cell(&mut self, cell: PeriodicCell) -> Result<(), DemError> {
        cell.validate()?;
        for (k, w) in self.walls.iter().enumerate() {
            check_wall_periodic(w, k)?;
        }
        if self.contacts.bonded_count() > 0 {
            return Err(DemError::InvalidInput {
                what: "periodic cell",
                index: 0,
                problem: format!(
                    "{} bonds already exist; set the periodic cell before State::add_bonds (bond reference geometry uses the minimum image)",
                    self.contacts.bonded_count()
                ),
            });
        }
        self.periodic = Some(cell);
        self.verlet.dirty = true;
        Ok(())
    }

    /// Set (or replace) the probe.
    pub fn set_probe(&mut self, probe: Probe) -> Result<(), DemError> {
        probe.validate()?;
        self.probe = Some(probe);
        if self.probe_log_interval_steps == 0 {
            self.probe_log_interval_steps = 1;
        }
        self.verlet.dirty = true;
        Ok(())
    }

    /// Create cohesive bonds between the given sphere pairs. Each bond starts force-free from the
    /// current overlap or gap (u_n^p = u_n now), with zero shear force. Pairs must belong to
    /// different clumps; a pair already bonded is an error. Returns the number of bonds created.
    pub fn add_bonds(&mut self, bonds: &[BondSpec]) -> Result<usize, DemError> {
        let n = self.spheres.len() as u32;
        let img = Imager::from(self.periodic.as_ref());
        // Centre distance vector i → j and the overlap of a pair (the same arithmetic for the
        // check and for the entry).
        let geometry = |i: u32, j: u32| {
            let xi = self.spheres.position_m[i as usize];
            let xj = self.spheres.position_m[j as usize];
            let d = img.delta(xj - xi);
            let dist = d.norm();
            let un = self.spheres.radius_m[i as usize] + self.spheres.radius_m[j as usize] - dist;
            (d, dist, un)
        };
        // Checked in input order; only the pair and its input index are kept (at 500 k spheres
        // a list of whole entries beside the merged one would set the run's memory peak).
        let mut keys: Vec<(u32, u32, u32)> = Vec::with_capacity(bonds.len());
        for (index, b) in bonds.iter().enumerate() {
            let err = |problem: String| DemError::InvalidInput {
                what: "bond",
                index,
                problem,
            };
            if b.sphere_a >= n || b.sphere_b >= n {
                return Err(err(format!(
                    "sphere index ({}, {}) out of range (have {n} spheres)",
                    b.sphere_a, b.sphere_b
                )));
            }
            let (i, j) = (b.sphere_a.min(b.sphere_b), b.sphere_a.max(b.sphere_b));
            if self.spheres.clump[i as usize] == self.spheres.clump[j as usize] {
                return Err(err(format!(
                    "spheres {i} and {j} belong to the same clump {}",
                    self.spheres.clump[i as usize]
                )));
            }
            for (name, v) in [
                ("normal_strength_n", b.normal_strength_n),
                ("shear_strength_n", b.shear_strength_n),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(err(format!("{name} must be finite and >= 0, found {v}")));
                }
            }
            if geometry(i, j).1 <= 0.0 {
                return Err(err(format!("spheres {i} and {j} have the same centre")));
            }
            keys.push((i, j, index as u32));
        }
        keys.sort_unstable();
        for w in keys.windows(2) {
            if (w[0].0, w[0].1) == (w[1].0, w[1].1) {
                return Err(DemError::InvalidInput {
                    what: "bond",
                    index: 0,
                    problem: format!("pair ({}, {}) listed twice", w[0].0, w[0].1),
                });
            }
        }
        // The entry of a new bond: force-free from the current overlap or gap.
        let entry = |&(i, j, index): &(u32, u32, u32)| {
            let (d, dist, un) = geometry(i, j);
            let b = &bonds[index as usize];
            let st = ContactState {
                flags: FLAG_ACTIVE | FLAG_BONDED,
                reference_overlap_m: un,
                normal: (d / dist).into(),
                shear_force_n: [0.0; 3],
                normal_strength_n: b.normal_strength_n,
                shear_strength_n: b.shear_strength_n,
            };
            let out = ContactOutput {
                force_n: [0.0; 3],
                overlap_m: un,
                normal_cross_force_n: [0.0; 3],
            };
            (st, out)
        };
        // Merge into the sorted contact list; an existing entry is replaced by the bond unless
        // it is already bonded.
        let old = std::mem::take(&mut self.contacts);
        let mut merged = ContactList::with_capacity(old.len() + keys.len());
        let (mut a, mut b) = (0usize, 0usize);
        while a < old.len() || b < keys.len() {
            let ka = (a < old.len()).then(|| (old.body1[a], old.body2[a]));
            let kb = (b < keys.len()).then(|| (keys[b].0, keys[b].1));
            match (ka, kb) {
                (Some(x), Some(y)) if x == y => {
                    if old.state[a].flags & FLAG_BONDED != 0 {
                        self.contacts = old;
                        return Err(DemError::InvalidInput {
                            what: "bond",
                            index: b,
                            problem: format!("pair ({}, {}) is already bonded", x.0, x.1),
                        });
                    }
                    let (st, out) = entry(&keys[b]);
                    merged.push(y.0, y.1, st, out, [0.0; 3]);
                    a += 1;
                    b += 1;
                }
                (Some(x), Some(y)) if x < y => {
                    merged.push(x.0, x.1, old.state[a], old.output[a], old.moment(a));
                    a += 1;
                }
                (Some(x), None) => {
                    merged.push(x.0, x.1, old.state[a], old.output[a], old.moment(a));
                    a += 1;
                }
                (_, Some(y)) => {
                    let (st, out) = entry(&keys[b]);
                    merged.push(y.0, y.1, st, out, [0.0; 3]);
                    b += 1;
                }
                (None, None) => unreachable!(),
            }
        }
        self.contacts = merged;
        self.contacts_generation += 1;
        Ok(keys.len())
    }

    /// Force exerted by the spheres on the probe at the last step [N] (None without a probe).
    pub fn probe_force_n(&self) -> Option<[f64; 3]> {
        self.probe.as_ref().map(|p| p.force_n)
    }

    /// Serialise to JSON (exact: floats round-trip bit for bit).
    pub fn to_json(&self) -> Result<String, DemError> {
        serde_json::to_string(self).map_err(|e| DemError::Checkpoint(e.to_string()))
    }

    /// Restore from [`State::to_json`] output.
    pub fn from_json(s: &str) -> Result<Self, DemError> {
        serde_json::from_str(s).map_err(|e| DemError::Checkpoint(e.to_string()))
    }

    /// Write a checkpoint file: JSON `{"checkpoint_format_version": N, "state": …}` (see
    /// [`CHECKPOINT_FORMAT_VERSION`]), written to a temporary file then renamed.
    pub fn save_checkpoint(&self, path: &std::path::Path) -> Result<(), DemError> {
        #[derive(Serialize)]
        struct Versioned<'a> {
            checkpoint_format_version: u32,
            state: &'a State,
        }
        let tmp = path.with_extension("tmp");
        let f = std::fs::File::create(&tmp)
            .map_err(|e| DemError::Checkpoint(format!("{}: {e}", tmp.display())))?;
        let mut w = std::io::BufWriter::new(f);
        let file = Versioned {
            checkpoint_format_version: CHECKPOINT_FORMAT_VERSION,
            state: self,
        };
        serde_json::to_writer(&mut w, &file)
            .map_err(|e| DemError::Checkpoint(format!("{}: {e}", tmp.display())))?;
        use std::io::Write;
        w.flush()
            .map_err(|e| DemError::Checkpoint(format!("{}: {e}", tmp.display())))?;
        drop(w);
        std::fs::rename(&tmp, path)
            .map_err(|e| DemError::Checkpoint(format!("{}: {e}", path.display())))
    }

    /// Read a checkpoint written by [`State::save_checkpoint`]: the current format, or format 1
    /// (a bare `State` object, written before the format carried a version). Any other version
    /// is refused with a message naming the file and both versions.
    pub fn load_checkpoint(path: &std::path::Path) -> Result<Self, DemError> {
        #[derive(Deserialize)]
        struct Versioned {
            checkpoint_format_version: u32,
            state: State,
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| DemError::Checkpoint(format!("{}: {e}", path.display())))?;
        let err = |e: serde_json::Error| DemError::Checkpoint(format!("{}: {e}", path.display()));
        let head: String = text
            .chars()
            .filter(|c| !c.is_whitespace())
            .take(40)
            .collect();
        if !head.starts_with("{\"checkpoint_format_version\":") {
            // Format 1: the state itself.
            return serde_json::from_str(&text).map_err(err);
        }
        // Read the version alone first, so that a future layout is refused by its number.
        #[derive(Deserialize)]
        struct VersionOnly {
            checkpoint_format_version: u32,
        }
        let v: VersionOnly = serde_json::from_str(&text).map_err(err)?;
        if v.checkpoint_format_version != CHECKPOINT_FORMAT_VERSION {
            return Err(DemError::Checkpoint(format!(
                "{}: checkpoint format version {} is not readable by this snowpen-dem (it reads versions 1 and {CHECKPOINT_FORMAT_VERSION}); rerun without the checkpoint (delete it) or use the snowpen version that wrote it",
                path.display(),
                v.checkpoint_format_version
            )));
        }
        let f: Versioned = serde_json::from_str(&text).map_err(err)?;
        debug_assert_eq!(f.checkpoint_format_version, CHECKPOINT_FORMAT_VERSION);
        Ok(f.state)
    }

    /// Total mass of the dynamic clumps [kg].
    pub fn dynamic_mass_kg(&self) -> f64 {
        self.clumps
            .mass_kg
            .iter()
            .zip(&self.clumps.kinematic)
            .filter(|(_, k)| !**k)
            .map(|(m, _)| m)
            .sum()
    }
}
