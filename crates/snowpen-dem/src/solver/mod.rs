//! The time stepper: broad phase, contact forces, force accumulation, leap-frog integration,
//! critical time step and watchdog. The [`Solver`] holds parameters and scratch buffers only;
//! the evolving data live in the caller's [`State`].

use std::time::Instant;

use nalgebra::{Quaternion, UnitQuaternion};
use rayon::iter::Either;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::broadphase::{boundary_candidates, merge_contacts, CellGrid};
use crate::error::DemError;
use crate::law::{CohesiveFrictional, ContactEvent, ContactKinematics, ContactLaw, LawOutput};
use crate::params::ValidDemParams;
use crate::periodic::Imager;
use crate::state::{
    BondBreak, BoundaryBody, BreakMode, ContactList, ContactOutput, ContactState, ProbeSample,
    State, TimeStepChange, FLAG_ACTIVE, FLAG_BONDED, V3,
};

/// Contacts per parallel work item (fixed: reductions are summed chunk by chunk in order, so
/// results do not depend on the number of threads). Small enough that a 5 k-sphere snow scene
/// (≈ 6 k pair candidates, 1.1 k clumps) splits into enough chunks to balance two threads: with
/// 2048 contacts and 1024 clumps per chunk its body pass had one full chunk and one of 112
/// clumps, and two threads were no faster than one.
pub const CONTACT_CHUNK: usize = 256;
/// Clumps per parallel work item of the body pass.
pub const BODY_CHUNK: usize = 64;
/// Flag of a load entry on the body-2 side of its pair contact (the contact index fits in the
/// lower 31 bits: a list has fewer than 2³¹ contacts).
const SECOND_BODY: u32 = 1 << 31;

mod bodies;
mod bookkeeping;
mod broad;
mod contacts;
mod isa;
mod rotation;
mod timestep;
mod zone;

pub use isa::{KernelIsa, KERNELS_ENV};
pub use rotation::free_rotation;
use rotation::{sign, v3};
pub use timestep::STIFFNESS_LEVELS;

/// Wall-clock time spent per phase [s] (only when profiling is on).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseTimes {
    /// Verlet checks and list rebuilds.
    pub broad_phase_s: f64,
    /// Contact kinematics and law (sphere pairs and boundaries).
    pub contacts_s: f64,
    /// The body pass: force/torque accumulation per sphere and clump, clump integration, member
    /// placement, Verlet motion.
    pub bodies_s: f64,
    /// Bookkeeping (events, boundary reactions, energy budget) and the watchdog.
    pub other_s: f64,
    /// Steps timed.
    pub steps: u64,
}

impl PhaseTimes {
    /// Sum of the phase times [s].
    pub fn total_s(&self) -> f64 {
        self.broad_phase_s + self.contacts_s + self.bodies_s + self.other_s
    }
}

/// Critical time step estimates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeStepEstimate {
    /// Stiffness-based critical step (leap-frog stability 2/√λ, λ an upper bound on the largest
    /// eigenvalue of the clumps' stiffness over mass and inertia, from the contacts that can
    /// load a clump before the next check: see [`Solver::critical_time_step`]) [s]; equals
    /// `p_wave_s` if no clump has any stiffness.
    pub critical_s: f64,
    /// Yade's P-wave step min R·√(ρ/E) over member spheres (ρ = clump mass / Σ member volumes) [s].
    pub p_wave_s: f64,
    /// Clump that limits the step (None if no stiffness anywhere).
    pub limiting_clump: Option<u32>,
    /// True if the limiting clump's fastest mode is mostly rotation (more of the mode's
    /// mass-weighted amplitude in rotation than in translation).
    #[serde(default)]
    pub limited_by_rotation: bool,
    /// Unbonded, untouching sphere pairs counted: gap at the last pair-list build ≤ this [m]
    /// (the Verlet skin when every candidate counts).
    #[serde(default)]
    pub pair_gap_m: f64,
    /// Unbonded, untouching sphere–probe/wall candidates counted: gap at the last boundary
    /// build ≤ this [m].
    #[serde(default)]
    pub boundary_gap_m: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct ChunkStats {
    elastic_j: f64,
    friction_j: f64,
    released_j: f64,
    events: u32,
    /// A pair contact's live flag changed (see [`ContactScratch::live`]).
    live_changed: bool,
}

#[derive(Debug, Clone, Copy, Default)]
struct ClumpChunkStats {
    kinetic_j: f64,
    damping_j: f64,
    gravity_j: f64,
    kinematic_j: f64,
    max_speed2: f64,
    non_finite: bool,
    frozen_kinetic_j: f64,
    asleep: usize,
    sleeps: u64,
    wakes: u64,
    sphere_updates: u64,
    /// Largest squared displacement of a member since the last pair-list rebuild [m²].
    pair_motion2_m2: f64,
    /// Largest squared displacement of a member since the last boundary-list rebuild [m²].
    boundary_motion2_m2: f64,
}

/// Member motion measured by the body pass of the step that ended at `step_count`, valid for
/// the next step's Verlet check while nothing else changed the state.
#[derive(Debug, Clone, Copy)]
struct VerletMotion {
    step_count: u64,
    generation: u64,
    pair_motion2_m2: f64,
    boundary_motion2_m2: f64,
}

/// Chunks per rayon task: all chunks on the calling thread when there is only one chunk or one
/// thread (no fork–join and no wake-up of idle workers), one chunk per task otherwise. Chunks
/// are fixed in size, so the results are the same either way.
fn min_chunks_per_task(chunks: usize) -> usize {
    if chunks < 2 || rayon::current_num_threads() < 2 {
        usize::MAX
    } else {
        1
    }
}

/// Element boundaries of the chunks of a work list over `n` elements, into `out`: chunk c holds
/// the list entries `c·size ..` and covers the elements from `out[c]` to `out[c + 1]` (from 0
/// for the first chunk, to `n` for the last). Without a list (every element) the chunks are
/// the fixed ranges of `size` elements.
fn chunk_bounds(list: Option<&[u32]>, n: usize, size: usize, out: &mut Vec<usize>) {
    out.clear();
    out.push(0);
    match list {
        None => {
            let mut a = 0;
            while a < n {
                a = (a + size).min(n);
                out.push(a);
            }
        }
        Some(l) => {
            out.extend((1..l.len().div_ceil(size)).map(|c| l[c * size] as usize));
            if !l.is_empty() {
                out.push(n);
            }
        }
    }
}

/// The elements of chunk `c` (see [`chunk_bounds`]).
#[inline]
fn chunk_items<'a>(
    list: Option<&'a [u32]>,
    bounds: &[usize],
    c: usize,
    size: usize,
) -> impl Iterator<Item = usize> + 'a {
    match list {
        None => Either::Left(bounds[c]..bounds[c + 1]),
        Some(l) => Either::Right(
            l[c * size..((c + 1) * size).min(l.len())]
                .iter()
                .map(|&k| k as usize),
        ),
    }
}

/// `s` cut at the chunk boundaries `bounds` (one slice per chunk).
fn split_at_bounds<'a, T>(mut s: &'a mut [T], bounds: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len().saturating_sub(1));
    for w in bounds.windows(2) {
        let (a, rest) = std::mem::take(&mut s).split_at_mut(w[1] - w[0]);
        out.push(a);
        s = rest;
    }
    out
}

/// Active-zone settings resolved for a state (see [`crate::DemParams::active_zone`]).
#[derive(Debug, Clone, Copy)]
struct ZoneSettings {
    /// Probe tip at time t, if there is a probe.
    tip: Option<V3>,
    radius_m: f64,
    speed_m_s: f64,
    /// None → 0.1 × weight per clump.
    force_n: Option<f64>,
    /// The displacement rule's length δ [m] (None: the force rule).
    displacement_m: Option<f64>,
    steps: u32,
}

/// The active zone's distance [m] from `x` to the probe: to the axis (vertical through the tip)
/// above the tip, to the tip below it.
#[inline]
pub fn probe_distance(x: &V3, tip: &V3) -> f64 {
    let d = x - tip;
    let h2 = d.x * d.x + d.y * d.y;
    if d.z >= 0.0 {
        h2.sqrt()
    } else {
        (h2 + d.z * d.z).sqrt()
    }
}

/// Scratch buffers for contact evaluation.
#[derive(Debug, Default)]
struct ContactScratch {
    event: Vec<u8>,
    event_forces: Vec<[f64; 2]>,
    stats: Vec<ChunkStats>,
    /// Per pair contact: 0 if its last evaluation left a force, torque arm term and moment that
    /// are all exactly zero (the output reset to its default, no stored moment), else 1. The body
    /// pass leaves the 0s out of the member loads: adding an exact zero to a sum that starts at
    /// +0 does not change it, so the loads are the same bits. All 1 after a list change. A 0
    /// also means the output holds its default (only the solver writes contact outputs).
    live: Vec<u8>,
}

impl ContactScratch {
    fn resize(&mut self, n: usize) {
        self.event.resize(n, 0);
        self.event_forces.resize(n, [0.0; 2]);
        self.stats
            .resize(n.div_ceil(CONTACT_CHUNK), ChunkStats::default());
    }
}

/// The watchdog stops a run when the energy residual (mechanical energy + dissipation − work
/// in) has grown by more than this factor × (initial mechanical energy + work put in). The
/// factor is large because leap-frog's *measured* energy (half-step velocities) oscillates far
/// from the conserved shadow energy near the stability limit: a stable two-body run at 0.99 of
/// the critical step exceeds 2× (test `case4_stability_limit_below_and_above`). A real blow-up
/// grows exponentially and passes any factor within a few checks.
const ENERGY_GROWTH_FACTOR: f64 = 100.0;

/// The DEM time stepper, generic over the contact law (static dispatch).
#[derive(Debug)]
pub struct Solver<L: ContactLaw = CohesiveFrictional> {
    params: ValidDemParams,
    law: L,
    grid: CellGrid,
    candidates: Vec<(u32, u32)>,
    seen_generation: u64,
    seen_len: (usize, usize),
    /// Per sphere, the range of its entries in `load_entries` (CSR offsets).
    load_start: Vec<u32>,
    /// Pair-contact indices per sphere, body-1 side first, [`SECOND_BODY`] set on the body-2 side.
    load_entries: Vec<u32>,
    /// The live entries of each sphere's range of `load_entries` (their contact's
    /// [`ContactScratch::live`] flag set), in the same order, at `load_start[s] .. live_end[s]`.
    live_entries: Vec<u32>,
    /// Per sphere, the end of its live entries in `live_entries`.
    live_end: Vec<u32>,
    /// A live flag changed since `live_entries` was last compacted.
    live_dirty: bool,
    /// Per sphere, the range of its boundary contacts (the list is sorted by sphere).
    bnd_start: Vec<u32>,
    pair_scratch: ContactScratch,
    bnd_scratch: ContactScratch,
    /// Member motion from the last body pass (None: measure it afresh).
    verlet_motion: Option<VerletMotion>,
    profiling: bool,
    times: PhaseTimes,
    max_speed_m_s: f64,
    /// Per-clump flags used when the active zone is off (all false, never written).
    off_asleep: Vec<bool>,
    off_calm: Vec<u32>,
    /// Active-zone work lists.
    zone: zone::ZoneLists,
    /// With the active zone, visit every clump and contact instead of the work lists.
    zone_visit_all: bool,
    /// This step uses the zone's work lists.
    lists: bool,
    /// Chunk boundaries of this step's pair and boundary work (see [`chunk_bounds`]).
    pair_bounds: Vec<usize>,
    bnd_bounds: Vec<usize>,
    /// Chunk boundaries of this step's body pass.
    body_bounds: Vec<usize>,
    /// The compiled copy of the pair and body kernels to run (available on this processor).
    isa: KernelIsa,
}

impl Solver<CohesiveFrictional> {
    /// A solver with Yade's cohesive-frictional law.
    pub fn new(params: &ValidDemParams) -> Self {
        Self::with_law(
            params,
            CohesiveFrictional {
                keep_reference_after_break: params.broken_bonds_keep_reference_overlap,
            },
        )
    }
}

impl<L: ContactLaw> Solver<L> {
    /// A solver with a custom law.
    pub fn with_law(params: &ValidDemParams, law: L) -> Self {
        Self {
            params: params.clone(),
            law,
            grid: CellGrid::default(),
            candidates: Vec::new(),
            seen_generation: u64::MAX,
            seen_len: (usize::MAX, usize::MAX),
            load_start: Vec::new(),
            load_entries: Vec::new(),
            live_entries: Vec::new(),
            live_end: Vec::new(),
            live_dirty: true,
            bnd_start: Vec::new(),
            pair_scratch: ContactScratch::default(),
            bnd_scratch: ContactScratch::default(),
            verlet_motion: None,
            profiling: false,
            times: PhaseTimes::default(),
            max_speed_m_s: f64::INFINITY,
            off_asleep: Vec::new(),
            off_calm: Vec::new(),
            zone: zone::ZoneLists::default(),
            zone_visit_all: false,
            lists: false,
            pair_bounds: Vec::new(),
            bnd_bounds: Vec::new(),
            body_bounds: Vec::new(),
            isa: KernelIsa::detect(),
        }
    }

    /// With the active zone on, visit every clump and evaluate every contact each step instead of
    /// following the zone's work lists (off by default). The zone decides the same either way
    /// and the trajectory is the same bit for bit; the work lists make a step cost in
    /// proportion to the awake part. For checking the lists.
    pub fn set_zone_visit_all(&mut self, on: bool) {
        self.zone_visit_all = on;
    }

    /// The compiled copy of the pair and body kernels this solver runs (see [`KernelIsa`]):
    /// the best one available unless [`KERNELS_ENV`] says `baseline`.
    pub fn kernel_isa(&self) -> KernelIsa {
        self.isa
    }

    /// Run the kernels compiled for `isa` (results are the same bits for every copy). Refused
    /// with [`DemError::InvalidParameter`] if this processor cannot run that copy.
    pub fn set_kernel_isa(&mut self, isa: KernelIsa) -> Result<(), DemError> {
        if !isa.available() {
            return Err(DemError::InvalidParameter {
                field: "kernel_isa",
                expected: "an instruction set this processor has",
                found: isa.name().to_string(),
            });
        }
        self.isa = isa;
        Ok(())
    }

    /// The parameters.
    pub fn params(&self) -> &ValidDemParams {
        &self.params
    }

    /// Switch per-phase timers on or off (off by default; costs a few clock reads per step).
    pub fn set_profiling(&mut self, on: bool) {
        self.profiling = on;
    }

    /// Accumulated phase times (reset with [`Solver::reset_phase_times`]).
    pub fn phase_times(&self) -> PhaseTimes {
        self.times
    }

    /// Reset the phase timers.
    pub fn reset_phase_times(&mut self) {
        self.times = PhaseTimes::default();
    }

    fn check_state(state: &State) -> Result<(), DemError> {
        let nc = state.clumps.len();
        let ns = state.spheres.len();
        let c = &state.clumps;
        let s = &state.spheres;
        let ok = c.principal_inertia_kg_m2.len() == nc
            && c.position_m.len() == nc
            && c.orientation.len() == nc
            && c.velocity_m_s.len() == nc
            && c.angular_momentum_kg_m2_s.len() == nc
            && c.angular_velocity_rad_s.len() == nc
            && c.kinematic.len() == nc
            && c.force_n.len() == nc
            && c.torque_n_m.len() == nc
            && c.first_sphere.len() == nc + 1
            && s.clump.len() == ns
            && s.offset_body_m.len() == ns
            && s.position_m.len() == ns
            && s.velocity_m_s.len() == ns
            && c.first_sphere.last().copied() == Some(ns as u32);
        if !ok || nc == 0 {
            return Err(DemError::InvalidInput {
                what: "clump",
                index: 0,
                problem: "inconsistent or empty clump/sphere arrays (build the state with State::add_clump)".into(),
            });
        }
        Ok(())
    }

    /// With a periodic cell: refuse a period too short for a unique minimum image (sphere pairs
    /// and the probe) and walls with a lateral normal.
    fn check_periodic(state: &State) -> Result<(), DemError> {
        let Some(cell) = state.periodic.as_ref() else {
            return Ok(());
        };
        cell.validate()?;
        for (k, w) in state.walls.iter().enumerate() {
            crate::state::check_wall_periodic(w, k)?;
        }
        let rmax = state.spheres.radius_m.iter().cloned().fold(0.0, f64::max);
        let skin = state.verlet.skin_m.max(0.0);
        let pair_range = 2.0 * rmax + skin;
        let probe_range = state
            .probe
            .as_ref()
            .map(|p| p.base_radius_m + rmax + skin)
            .unwrap_or(0.0);
        for (a, name) in ["x", "y"].iter().enumerate() {
            let l = cell.length_m[a];
            let (need, why) = if probe_range > pair_range {
                (
                    2.0 * probe_range,
                    "2 × (probe base radius + largest sphere radius + Verlet skin)",
                )
            } else {
                (
                    2.0 * pair_range,
                    "2 × (2 × largest sphere radius + Verlet skin)",
                )
            };
            if l <= need {
                return Err(DemError::InvalidInput {
                    what: "periodic cell",
                    index: a,
                    problem: format!(
                        "period along {name} is {l:e} m but must exceed {why} = {need:e} m (largest sphere radius {rmax:e} m, skin {skin:e} m{}) so that every contact has a unique minimum image; use a wider sample or a smaller probe",
                        state.probe.as_ref().map(|p| format!(", probe base radius {:e} m", p.base_radius_m)).unwrap_or_default()
                    ),
                });
            }
        }
        Ok(())
    }

    /// Build the contact lists, fix the time step and check it against the stability limit.
    /// Called automatically by the first [`Solver::step`]; returns the critical-step estimate.
    pub fn prepare(&mut self, state: &mut State) -> Result<TimeStepEstimate, DemError> {
        Self::check_state(state)?;
        if state.verlet.skin_m <= 0.0 {
            let mean_r = state.spheres.radius_m.iter().sum::<f64>() / state.spheres.len() as f64;
            state.verlet.skin_m = self.params.verlet_skin_fraction * mean_r;
        }
        Self::check_periodic(state)?;
        self.rebuild_pairs(state);
        self.rebuild_boundary(state);
        state.verlet.dirty = false;
        let mut est = self.refine_step_bound(state, timestep::REFINE_ROUNDS);
        let target = self.params.mass_scaling_time_step_s.or(self
            .params
            .mass_scaling_step_factor
            .map(|f| f * est.critical_s));
        if let Some(target) = target {
            if state.clumps.mass_scale.is_empty() && est.critical_s < target {
                self.scale_masses(state, target);
                est = self.refine_step_bound(state, timestep::REFINE_ROUNDS);
            }
        }
        let dt = if state.time_step_s > 0.0 {
            state.time_step_s
        } else {
            self.params
                .time_step_s
                .unwrap_or(self.params.time_step_safety * est.critical_s)
        };
        if dt > est.critical_s && !self.params.allow_unstable_time_step {
            return Err(DemError::TimeStepAboveStabilityLimit {
                dt_s: dt,
                critical_s: est.critical_s,
                diagnosis: self.timestep_diagnosis(state, &est),
            });
        }
        state.time_step_s = dt;
        self.max_speed_m_s = self.watchdog_speed(state);
        Ok(est)
    }

    fn timestep_diagnosis(&self, state: &State, est: &TimeStepEstimate) -> String {
        let who = match est.limiting_clump {
            Some(c) => format!(
                "clump {c} (mass {:e} kg) with its {} contact stiffness limits the step",
                state.clumps.mass_kg[c as usize],
                if est.limited_by_rotation {
                    "rotational"
                } else {
                    "translational"
                }
            ),
            None => "no contact stiffness; the P-wave step is used".into(),
        };
        format!(
            "{who}; set time_step_s <= {:e} s or time_step_safety < 1 (0.5 is a safe default), or lower young_modulus_pa",
            est.critical_s
        )
    }

    fn watchdog_speed(&self, state: &State) -> f64 {
        if let Some(v) = self.params.watchdog_max_speed_m_per_s {
            return v;
        }
        (100.0 * Self::prescribed_speed(state)).max(1.0)
    }

    /// Fastest prescribed speed (probe, walls, kinematic clumps) [m s⁻¹].
    fn prescribed_speed(state: &State) -> f64 {
        let mut vmax: f64 = 0.0;
        if let Some(p) = &state.probe {
            vmax = vmax.max(p.velocity_m_s.norm());
        }
        for w in &state.walls {
            vmax = vmax.max(w.velocity_m_s.norm());
        }
        for c in 0..state.clumps.len() {
            if state.clumps.kinematic[c] {
                vmax = vmax.max(state.clumps.velocity_m_s[c].norm());
            }
        }
        vmax
    }

    fn zone_settings(&self, state: &State) -> ZoneSettings {
        let p = &self.params;
        let tip = state.probe.as_ref().map(|pr| pr.tip_position_m);
        let radius_m = p.active_zone_radius_m.unwrap_or_else(|| {
            p.active_zone_radius_factor
                * state
                    .probe
                    .as_ref()
                    .map(|pr| pr.base_radius_m)
                    .unwrap_or(0.0)
        });
        let speed_m_s = p.sleep_speed_m_per_s.unwrap_or_else(|| {
            if p.sleep_displacement_m.is_some() {
                // The displacement rule measures the motion by its kinetic energy.
                return f64::INFINITY;
            }
            let v = Self::prescribed_speed(state);
            if v > 0.0 {
                1e-3 * v
            } else {
                1e-6
            }
        });
        ZoneSettings {
            tip,
            radius_m,
            speed_m_s,
            force_n: p.sleep_force_n,
            displacement_m: p.sleep_displacement_m,
            steps: p.sleep_steps,
        }
    }

    /// Advance the state by one time step. Phases, in order (two parallel passes per step):
    /// 1. **Broad phase** ([`broad`]): Verlet check (the member motion measured by the previous
    ///    step's body pass, or a fresh sweep after a rebuild or a change by the caller); rebuild
    ///    the candidate lists (cell grid) and merge them with the persistent contacts when a
    ///    sphere (or the probe/walls) moved more than half the skin; re-check the time step
    ///    against the stability limit after a rebuild.
    /// 2. **Contacts** ([`contacts`], parallel): geometry (overlap, normal, shear increment with
    ///    Yade's anti-ratcheting relative velocity, frame rotation) and the contact law for every
    ///    sphere pair and every sphere–wall/probe candidate; results per contact.
    /// 3. **Bodies** ([`bodies`], parallel, one pass per clump): force and torque per member
    ///    sphere (its contacts in list order) summed per clump (members in order); leap-frog with
    ///    Cundall damping per component and gravity; rotation by angular momentum with damping on
    ///    the torque and the exact-splitting free rotation for aspherical clumps; kinematic clumps
    ///    move at their prescribed velocity; sleep and wake; members placed from the pose; the
    ///    members' motion since the last rebuild.
    /// 4. **Bookkeeping** ([`bookkeeping`]): bond-break events, probe and wall reactions,
    ///    energy budget; probe and walls moved; time advanced; **watchdog** every
    ///    `watchdog_interval_steps` (non-finite values, speeds, energy balance →
    ///    [`DemError::BlowUp`] with a diagnosis).
    ///
    /// Phases 2 and 3 split their work into fixed chunks reduced in chunk order (same bits for
    /// any thread count); with one chunk or one thread they run on the calling thread.
    ///
    /// Step in a loop from *inside* a rayon pool (`ThreadPool::install`, `rayon::scope`): called
    /// from a thread outside the pool, each parallel phase is handed to the pool and waited for,
    /// which on small scenes costs more than the step (the demo's 686-sphere scene ran 2.2× slower
    /// that way). Results are the same either way.
    pub fn step(&mut self, state: &mut State) -> Result<(), DemError> {
        if state.time_step_s <= 0.0 {
            self.prepare(state)?;
        } else if self.seen_generation != state.contacts_generation {
            // First step of this solver on a restored or modified state.
            Self::check_state(state)?;
            Self::check_periodic(state)?;
        }
        if !self.max_speed_m_s.is_finite() {
            self.max_speed_m_s = self.watchdog_speed(state);
        }
        let t0 = self.profiling.then(Instant::now);
        self.broad_phase(state)?;
        for list in [&mut state.contacts, &mut state.boundary_contacts] {
            if list.moment_n_m.len() != list.len() {
                list.moment_n_m.resize(list.len(), [0.0; 3]);
            }
        }
        self.refresh_indices(state);
        let nc = state.clumps.len();
        if self.params.active_zone {
            state.sleep.asleep.resize(nc, false);
            state.sleep.calm_steps.resize(nc, 0);
        } else if self.off_asleep.len() != nc {
            self.off_asleep = vec![false; nc];
            self.off_calm = vec![0; nc];
        }
        self.lists = self.params.active_zone && !self.zone_visit_all;
        if self.lists {
            self.zone_begin_step(state);
        } else if self.params.active_zone {
            self.zone_rest_flags(state);
        }
        let t1 = self.profiling.then(Instant::now);
        self.contact_forces(state, self.lists);
        let t2 = self.profiling.then(Instant::now);
        let (mut stats, events) = self.bodies(state);
        if self.lists {
            let m = self.zone_end_step(state, &events);
            stats.pair_motion2_m2 = stats.pair_motion2_m2.max(m[0]);
            stats.boundary_motion2_m2 = stats.boundary_motion2_m2.max(m[1]);
            state.sleep.asleep_count = self.zone.asleep_count;
        }
        let t3 = self.profiling.then(Instant::now);
        let res = self.bookkeeping(state, stats);
        // The body pass measured the members' motion for the next step's Verlet check.
        self.verlet_motion = Some(VerletMotion {
            step_count: state.step_count,
            generation: state.contacts_generation,
            pair_motion2_m2: stats.pair_motion2_m2,
            boundary_motion2_m2: stats.boundary_motion2_m2,
        });
        if let (Some(t0), Some(t1), Some(t2), Some(t3)) = (t0, t1, t2, t3) {
            let t4 = Instant::now();
            self.times.broad_phase_s += (t1 - t0).as_secs_f64();
            self.times.contacts_s += (t2 - t1).as_secs_f64();
            self.times.bodies_s += (t3 - t2).as_secs_f64();
            self.times.other_s += (t4 - t3).as_secs_f64();
            self.times.steps += 1;
        }
        res
    }

    /// Run `n` steps, stopping at the first error.
    pub fn run(&mut self, state: &mut State, n: u64) -> Result<(), DemError> {
        for _ in 0..n {
            self.step(state)?;
        }
        Ok(())
    }

    /// Run up to `n` steps, calling `progress(&state)` every `every` steps (and after the last);
    /// the callback returns false to stop early (e.g. to checkpoint on Ctrl-C). Returns the
    /// number of steps done.
    pub fn run_with_progress(
        &mut self,
        state: &mut State,
        n: u64,
        every: u64,
        mut progress: impl FnMut(&State) -> bool,
    ) -> Result<u64, DemError> {
        let every = every.max(1);
        for k in 1..=n {
            self.step(state)?;
            if (k % every == 0 || k == n) && !progress(state) {
                return Ok(k);
            }
        }
        Ok(n)
    }
}
