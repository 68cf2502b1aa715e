//! The time stepper: broad phase, contact forces, force accumulation, leap-frog integration,
//! critical time step and watchdog. The [`Solver`] holds parameters and scratch buffers only;
//! the evolving data live in the caller's [`State`].

use std::time::Instant;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::broadphase::{boundary_candidates, merge_contacts, CellGrid};
use crate::error::DemError;
use crate::law::{CohesiveFrictional, ContactEvent, ContactKinematics, ContactLaw, LawOutput};
use crate::params::ValidDemParams;
use crate::periodic::Imager;
use crate::state::{
    BondBreak, BoundaryBody, BreakMode, ContactList, ContactOutput, ContactState, ProbeSample,
    State, FLAG_ACTIVE, FLAG_BONDED, V3,
};

/// Contacts per parallel work item (fixed: reductions are summed chunk by chunk in order, so
/// results do not depend on the number of threads).
const CONTACT_CHUNK: usize = 2048;
/// Spheres or clumps per parallel work item.
const BODY_CHUNK: usize = 1024;

/// Wall-clock time spent per phase [s] (only when profiling is on).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseTimes {
    /// Verlet checks and list rebuilds.
    pub broad_phase_s: f64,
    /// Contact kinematics and law (sphere pairs and boundaries).
    pub contacts_s: f64,
    /// Per-sphere and per-clump force/torque accumulation, events, energy sums.
    pub accumulation_s: f64,
    /// Clump integration and member update.
    pub integration_s: f64,
    /// Watchdog and bookkeeping.
    pub other_s: f64,
    /// Steps timed.
    pub steps: u64,
}

/// Critical time step estimates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeStepEstimate {
    /// Stiffness-based critical step (leap-frog stability, √2·√(m/K) over clumps, translation and
    /// rotation, assuming every Verlet candidate is in contact) [s]; equals `p_wave_s` if no
    /// clump has any stiffness.
    pub critical_s: f64,
    /// Yade's P-wave step min R·√(ρ/E) over member spheres (ρ = clump mass / Σ member volumes) [s].
    pub p_wave_s: f64,
    /// Clump that limits the step (None if no stiffness anywhere).
    pub limiting_clump: Option<u32>,
}

#[derive(Debug, Clone, Copy, Default)]
struct ChunkStats {
    elastic_j: f64,
    friction_j: f64,
    released_j: f64,
    events: u32,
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
    steps: u32,
}

/// Distance from `x` to the probe: to the axis (vertical through the tip) above the tip, to the
/// tip below it.
#[inline]
fn probe_distance(x: &V3, tip: &V3) -> f64 {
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
    spare: ContactList,
    seen_generation: u64,
    seen_len: (usize, usize),
    by_i_start: Vec<u32>,
    by_j_start: Vec<u32>,
    by_j_list: Vec<u32>,
    bnd_start: Vec<u32>,
    pair_scratch: ContactScratch,
    bnd_scratch: ContactScratch,
    sphere_force: Vec<V3>,
    sphere_torque: Vec<V3>,
    clump_rot: Vec<Matrix3<f64>>,
    clump_stats: Vec<ClumpChunkStats>,
    profiling: bool,
    times: PhaseTimes,
    max_speed_m_s: f64,
    /// Per-clump flags used when the active zone is off (all false, never written).
    off_asleep: Vec<bool>,
    off_calm: Vec<u32>,
    /// Per clump: skipped (asleep) during the current step's integration.
    clump_skipped: Vec<bool>,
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

#[inline]
fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// sign(x) ∈ {−1, 0, 1} (0 for ±0 and NaN), branch-free.
#[inline]
fn sign(x: f64) -> f64 {
    ((x > 0.0) as i32 - (x < 0.0) as i32) as f64
}

/// sin and cos; Taylor series for small angles (exact to rounding for |θ| < 1e-3: the first
/// neglected terms are θ⁷/5040 and θ⁸/40320), libm otherwise.
#[inline]
fn sin_cos_small(theta: f64) -> (f64, f64) {
    if theta.abs() < 1e-3 {
        let t2 = theta * theta;
        // Multiplications by reciprocal constants (no divisions in the hot loop).
        let s = theta * (1.0 - t2 * (1.0 / 6.0) * (1.0 - t2 * (1.0 / 20.0)));
        let c = 1.0 - t2 * 0.5 * (1.0 - t2 * (1.0 / 12.0) * (1.0 - t2 * (1.0 / 30.0)));
        (s, c)
    } else {
        theta.sin_cos()
    }
}

/// Free rigid-body rotation over `dt` at constant world angular momentum `l`, by the symplectic
/// splitting of Dullweber, Leimkuhler & McLachlan (1997): exact rotations about the principal
/// axes 1(dt/2) 2(dt/2) 3(dt) 2(dt/2) 1(dt/2). Conserves |L| exactly and the rotational energy
/// without drift (bounded O(dt²) error). Returns the new orientation and world angular velocity.
#[inline]
pub fn free_rotation(
    q: &UnitQuaternion<f64>,
    l: &V3,
    inertia: &V3,
    dt: f64,
) -> (UnitQuaternion<f64>, V3) {
    let mut lb = q.inverse_transform_vector(l);
    let qi = q.quaternion();
    let (mut w, mut x, mut y, mut z) = (qi.w, qi.i, qi.j, qi.k);
    let rate = V3::new(dt / inertia[0], dt / inertia[1], dt / inertia[2]);
    for (axis, frac) in [(0usize, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)] {
        let theta = frac * rate[axis] * lb[axis];
        let (s, c) = sin_cos_small(theta);
        let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
        let (la, lbb) = (lb[a], lb[b]);
        lb[a] = c * la + s * lbb;
        lb[b] = -s * la + c * lbb;
        // q ← q ⊗ (cos θ/2, sin θ/2 e_axis), written out for the axis-aligned factor.
        let (hs, hc) = sin_cos_small(0.5 * theta);
        (w, x, y, z) = match axis {
            0 => (
                w * hc - x * hs,
                w * hs + x * hc,
                y * hc + z * hs,
                z * hc - y * hs,
            ),
            1 => (
                w * hc - y * hs,
                x * hc - z * hs,
                w * hs + y * hc,
                x * hs + z * hc,
            ),
            _ => (
                w * hc - z * hs,
                x * hc + y * hs,
                y * hc - x * hs,
                w * hs + z * hc,
            ),
        };
    }
    let qq = Quaternion::new(w, x, y, z);
    let qn = UnitQuaternion::from_quaternion(qq);
    let w = qn.transform_vector(&lb.component_div(inertia));
    (qn, w)
}

impl<L: ContactLaw> Solver<L> {
    /// A solver with a custom law.
    pub fn with_law(params: &ValidDemParams, law: L) -> Self {
        Self {
            params: params.clone(),
            law,
            grid: CellGrid::default(),
            candidates: Vec::new(),
            spare: ContactList::default(),
            seen_generation: u64::MAX,
            seen_len: (usize::MAX, usize::MAX),
            by_i_start: Vec::new(),
            by_j_start: Vec::new(),
            by_j_list: Vec::new(),
            bnd_start: Vec::new(),
            pair_scratch: ContactScratch::default(),
            bnd_scratch: ContactScratch::default(),
            sphere_force: Vec::new(),
            sphere_torque: Vec::new(),
            clump_rot: Vec::new(),
            clump_stats: Vec::new(),
            profiling: false,
            times: PhaseTimes::default(),
            max_speed_m_s: f64::INFINITY,
            off_asleep: Vec::new(),
            off_calm: Vec::new(),
            clump_skipped: Vec::new(),
        }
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
        let est = self.critical_time_step(state);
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
                "clump {c} (mass {:e} kg) with its contact stiffness limits the step",
                state.clumps.mass_kg[c as usize]
            ),
            None => "no contact stiffness; the P-wave step is used".into(),
        };
        format!(
            "{who}; set time_step_s <= {:e} s or time_step_safety < 1 (0.5 is a safe default), or lower young_modulus_pa",
            est.critical_s
        )
    }

    fn watchdog_speed(&self, state: &State) -> f64 {
        if let Some(v) = self.params.watchdog_max_speed_m_s {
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
        let speed_m_s = p.sleep_speed_m_s.unwrap_or_else(|| {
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
            steps: p.sleep_steps,
        }
    }

    /// Critical time step from the clump masses and the stiffnesses of all current Verlet
    /// candidates (sphere pairs, walls, probe), and the P-wave bound for comparison.
    pub fn critical_time_step(&self, state: &State) -> TimeStepEstimate {
        let p = &self.params;
        let e = p.young_modulus_pa;
        let sp = &state.spheres;
        let cl = &state.clumps;
        let nc = cl.len();
        let img = Imager::from(state.periodic.as_ref());
        let mut kt = vec![V3::zeros(); nc];
        let mut kr = vec![V3::zeros(); nc];
        let mut kr_extra = vec![V3::zeros(); nc];
        let mut add = |s: usize, n: &V3, kn: f64, ks: f64, contact: &V3| {
            let c = sp.clump[s] as usize;
            kt[c] += V3::repeat(ks) + (kn - ks) * n.component_mul(n);
            let r = contact - cl.position_m[c];
            let nxr = n.cross(&r);
            let r2 = r.norm_squared();
            kr[c] +=
                ks * (V3::repeat(r2) - r.component_mul(&r)) + (kn - ks) * nxr.component_mul(&nxr);
        };
        for k in 0..state.contacts.len() {
            let (i, j) = (
                state.contacts.body1[k] as usize,
                state.contacts.body2[k] as usize,
            );
            let d = img.delta(sp.position_m[j] - sp.position_m[i]);
            let dist = d.norm();
            if dist <= 0.0 {
                continue;
            }
            let n = d / dist;
            let (ri, rj) = (sp.radius_m[i], sp.radius_m[j]);
            let kn = 2.0 * e * ri * rj / (ri + rj);
            let ks = p.stiffness_ratio * kn;
            // Lever arms to each sphere's own surface point (a stretched bond keeps them short).
            add(i, &n, kn, ks, &(sp.position_m[i] + ri * n));
            add(j, &n, kn, ks, &(sp.position_m[j] - rj * n));
            if p.moment_law && state.contacts.state[k].flags & FLAG_BONDED != 0 {
                let kr = p.rolling_stiffness_factor * ri * rj * ks;
                let ktw = p.twisting_stiffness_factor * ri * rj * ks;
                let km = V3::repeat(kr) + (ktw - kr) * n.component_mul(&n);
                kr_extra[sp.clump[i] as usize] += km;
                kr_extra[sp.clump[j] as usize] += km;
            }
        }
        for k in 0..state.boundary_contacts.len() {
            let s = state.boundary_contacts.body1[k] as usize;
            let r = sp.radius_m[s];
            let n = match BoundaryBody::from_code(state.boundary_contacts.body2[k]) {
                BoundaryBody::Wall(w) => match state.walls.get(w as usize) {
                    Some(wall) => wall.normal,
                    None => continue,
                },
                BoundaryBody::Probe => match &state.probe {
                    Some(pr) => {
                        pr.surface_point(&img.near(&sp.position_m[s], &pr.tip_position_m))
                            .normal
                    }
                    None => continue,
                },
            };
            let kn = e * r;
            let c = sp.position_m[s] - r * n;
            add(s, &n, kn, p.stiffness_ratio * kn, &c);
        }
        if state.probe.is_some() {
            // Any sphere may meet the probe later: a virtual contact of kn = E·R in the
            // worst direction, acting at the far side of the sphere.
            for s in 0..sp.len() {
                let c = sp.clump[s] as usize;
                let kn = e * sp.radius_m[s];
                let arm = (sp.position_m[s] - cl.position_m[c]).norm() + sp.radius_m[s];
                kt[c] += V3::repeat(kn);
                kr[c] += V3::repeat(kn * arm * arm);
            }
        }
        for (a, b) in kr.iter_mut().zip(&kr_extra) {
            *a += b;
        }
        let mut best = f64::INFINITY;
        let mut who = None;
        for c in 0..nc {
            if cl.kinematic[c] {
                continue;
            }
            let ktm = kt[c].max();
            let krm = kr[c].max();
            let mut ratio = f64::INFINITY;
            if ktm > 0.0 {
                ratio = ratio.min(cl.mass_kg[c] / ktm);
            }
            if krm > 0.0 {
                ratio = ratio.min(cl.principal_inertia_kg_m2[c].min() / krm);
            }
            let dt = std::f64::consts::SQRT_2 * ratio.sqrt();
            if dt < best {
                best = dt;
                who = Some(c as u32);
            }
        }
        let mut pw = f64::INFINITY;
        for c in 0..nc {
            let (a, b) = (cl.first_sphere[c] as usize, cl.first_sphere[c + 1] as usize);
            let vol: f64 = sp.radius_m[a..b]
                .iter()
                .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r * r * r)
                .sum();
            let rho = cl.mass_kg[c] / vol;
            for r in &sp.radius_m[a..b] {
                pw = pw.min(r * (rho / e).sqrt());
            }
        }
        if best.is_infinite() {
            who = None;
            best = pw;
        }
        TimeStepEstimate {
            critical_s: best,
            p_wave_s: pw,
            limiting_clump: who,
        }
    }

    fn rebuild_pairs(&mut self, state: &mut State) {
        let skin = state.verlet.skin_m;
        let sp = &state.spheres;
        let rmax = sp.radius_m.iter().cloned().fold(0.0, f64::max);
        self.grid
            .build_periodic(&sp.position_m, 2.0 * rmax + skin, state.periodic.as_ref());
        self.grid.candidate_pairs(
            &sp.position_m,
            &sp.radius_m,
            &sp.clump,
            skin,
            &mut self.candidates,
        );
        merge_contacts(&state.contacts, &self.candidates, &mut self.spare);
        std::mem::swap(&mut state.contacts, &mut self.spare);
        state.verlet.sphere_reference_m.clone_from(&sp.position_m);
        state.verlet.pair_builds += 1;
        state.contacts_generation += 1;
    }

    fn rebuild_boundary(&mut self, state: &mut State) {
        let skin = state.verlet.skin_m;
        let sp = &state.spheres;
        boundary_candidates(
            &sp.position_m,
            &sp.radius_m,
            &state.walls,
            state.probe.as_ref(),
            state.periodic.as_ref(),
            skin,
            &mut self.candidates,
        );
        merge_contacts(&state.boundary_contacts, &self.candidates, &mut self.spare);
        std::mem::swap(&mut state.boundary_contacts, &mut self.spare);
        state
            .verlet
            .boundary_sphere_reference_m
            .clone_from(&sp.position_m);
        state.verlet.probe_reference_m = state
            .probe
            .as_ref()
            .map(|p| p.tip_position_m)
            .unwrap_or_default();
        state.verlet.wall_reference_m = state.walls.iter().map(|w| w.point_m).collect();
        state.verlet.boundary_builds += 1;
        state.contacts_generation += 1;
    }

    fn refresh_indices(&mut self, state: &State) {
        let key = (state.contacts.len(), state.boundary_contacts.len());
        if self.seen_generation == state.contacts_generation && self.seen_len == key {
            return;
        }
        let ns = state.spheres.len();
        let c = &state.contacts;
        self.by_i_start.clear();
        self.by_i_start.resize(ns + 1, 0);
        self.by_j_start.clear();
        self.by_j_start.resize(ns + 1, 0);
        for k in 0..c.len() {
            self.by_i_start[c.body1[k] as usize + 1] += 1;
            self.by_j_start[c.body2[k] as usize + 1] += 1;
        }
        for s in 0..ns {
            self.by_i_start[s + 1] += self.by_i_start[s];
            self.by_j_start[s + 1] += self.by_j_start[s];
        }
        self.by_j_list.resize(c.len(), 0);
        let mut fill: Vec<u32> = self.by_j_start[..ns].to_vec();
        for k in 0..c.len() {
            let j = c.body2[k] as usize;
            self.by_j_list[fill[j] as usize] = k as u32;
            fill[j] += 1;
        }
        let b = &state.boundary_contacts;
        self.bnd_start.clear();
        self.bnd_start.resize(ns + 1, 0);
        for k in 0..b.len() {
            self.bnd_start[b.body1[k] as usize + 1] += 1;
        }
        for s in 0..ns {
            self.bnd_start[s + 1] += self.bnd_start[s];
        }
        self.pair_scratch.resize(c.len());
        self.bnd_scratch.resize(b.len());
        self.sphere_force.resize(ns, V3::zeros());
        self.sphere_torque.resize(ns, V3::zeros());
        let nc = state.clumps.len();
        self.clump_rot.resize(nc, Matrix3::identity());
        self.clump_stats
            .resize(nc.div_ceil(BODY_CHUNK), ClumpChunkStats::default());
        self.seen_generation = state.contacts_generation;
        self.seen_len = key;
    }

    /// Verlet check: rebuild the sphere-pair list when a sphere moved more than skin/2 since the
    /// last build, the boundary list when a sphere plus the probe/walls moved more than skin/2.
    fn broad_phase(&mut self, state: &mut State) -> Result<(), DemError> {
        let half = 0.5 * state.verlet.skin_m;
        if state.verlet.dirty {
            // The caller may have changed the cell, walls or probe.
            Self::check_periodic(state)?;
        }
        let (mut pair_rebuild, mut bnd_rebuild) = (state.verlet.dirty, state.verlet.dirty);
        if !state.verlet.dirty {
            let sp = &state.spheres.position_m;
            let (d_pair, d_bnd) = sp
                .par_chunks(BODY_CHUNK)
                .zip(state.verlet.sphere_reference_m.par_chunks(BODY_CHUNK))
                .zip(
                    state
                        .verlet
                        .boundary_sphere_reference_m
                        .par_chunks(BODY_CHUNK),
                )
                .map(|((x, r1), r2)| {
                    let mut m = (0.0f64, 0.0f64);
                    for k in 0..x.len() {
                        m.0 = m.0.max((x[k] - r1[k]).norm_squared());
                        m.1 = m.1.max((x[k] - r2[k]).norm_squared());
                    }
                    m
                })
                .reduce(|| (0.0, 0.0), |a, b| (a.0.max(b.0), a.1.max(b.1)));
            pair_rebuild = d_pair.sqrt() > half;
            let mut body_move: f64 = 0.0;
            if let Some(p) = &state.probe {
                body_move =
                    body_move.max((p.tip_position_m - state.verlet.probe_reference_m).norm());
            }
            for (w, r) in state.walls.iter().zip(&state.verlet.wall_reference_m) {
                body_move = body_move.max((w.point_m - r).norm());
            }
            bnd_rebuild = d_bnd.sqrt() + body_move > half;
        }
        if pair_rebuild {
            self.rebuild_pairs(state);
        }
        if bnd_rebuild {
            self.rebuild_boundary(state);
        }
        state.verlet.dirty = false;
        if pair_rebuild || bnd_rebuild {
            let est = self.critical_time_step(state);
            if state.time_step_s > est.critical_s && !self.params.allow_unstable_time_step {
                return Err(DemError::TimeStepAboveStabilityLimit {
                    dt_s: state.time_step_s,
                    critical_s: est.critical_s,
                    diagnosis: format!(
                        "new contacts stiffened the packing during the run; {}",
                        self.timestep_diagnosis(state, &est)
                    ),
                });
            }
        }
        Ok(())
    }

    /// Advance the state by one time step. Phases, in order:
    /// 1. **Broad phase**: Verlet check; rebuild the candidate lists (cell grid) and merge them
    ///    with the persistent contacts when a sphere (or the probe/walls) moved more than half
    ///    the skin; re-check the time step against the stability limit after a rebuild.
    /// 2. **Contacts** (parallel): geometry (overlap, normal, shear increment with Yade's
    ///    anti-ratcheting relative velocity, frame rotation) and the contact law for every
    ///    sphere pair and every sphere–wall/probe candidate; results per contact.
    /// 3. **Accumulation** (parallel, fixed order): force and torque per sphere (its contacts in
    ///    list order), then per clump (members in order); bond-break events, probe and wall
    ///    forces, elastic energy.
    /// 4. **Integration** (parallel): leap-frog with Cundall damping per component and gravity;
    ///    rotation by angular momentum with damping on the torque and the exact-splitting free
    ///    rotation for aspherical clumps; kinematic clumps move at their prescribed velocity.
    /// 5. **Members and bodies**: member spheres placed from the clump poses; probe and walls
    ///    moved; time advanced.
    /// 6. **Watchdog** every `watchdog_interval_steps`: non-finite values, speeds, energy
    ///    balance → [`DemError::BlowUp`] with a diagnosis.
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
        self.clump_skipped.resize(nc, false);
        let t1 = self.profiling.then(Instant::now);
        self.contact_forces(state);
        let t2 = self.profiling.then(Instant::now);
        self.accumulate(state);
        let t3 = self.profiling.then(Instant::now);
        let stats = self.integrate(state);
        let t4 = self.profiling.then(Instant::now);
        let res = self.bookkeeping(state, stats);
        if let (Some(t0), Some(t1), Some(t2), Some(t3), Some(t4)) = (t0, t1, t2, t3, t4) {
            let t5 = Instant::now();
            self.times.broad_phase_s += (t1 - t0).as_secs_f64();
            self.times.contacts_s += (t2 - t1).as_secs_f64();
            self.times.accumulation_s += (t3 - t2).as_secs_f64();
            self.times.integration_s += (t4 - t3).as_secs_f64();
            self.times.other_s += (t5 - t4).as_secs_f64();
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

    fn contact_forces(&mut self, state: &mut State) {
        let p = &self.params;
        let dt = state.time_step_s;
        let e = p.young_modulus_pa;
        let ratio = p.stiffness_ratio;
        let mu = p.friction_coefficient;
        let ratchet = p.avoid_granular_ratcheting;
        let law = &self.law;
        let sp = &state.spheres;
        let w_clump = &state.clumps.angular_velocity_rad_s;
        let img = Imager::from(state.periodic.as_ref());
        let periodic = state.periodic.is_some();
        // Active zone: contacts between two sleeping clumps (or a sleeping clump and a fixed
        // wall) are frozen: both bodies are at rest, so the overlap, normal and forces do not
        // change; only their elastic energy is re-counted.
        let zone_on = p.active_zone;
        let asleep: &[bool] = &state.sleep.asleep;
        let frozen_elastic = |s: &ContactState, o: &ContactOutput, kn: f64| -> f64 {
            if s.flags & FLAG_ACTIVE == 0 {
                return 0.0;
            }
            let fs = v3(s.shear_force_n);
            let fnorm = (v3(o.force_n) - fs).dot(&v3(s.normal));
            let ks = ratio * kn;
            let shear = if ks > 0.0 {
                0.5 * fs.norm_squared() / ks
            } else {
                0.0
            };
            0.5 * fnorm * fnorm / kn + shear
        };
        {
            let c = &mut state.contacts;
            let (b1, b2) = (&c.body1, &c.body2);
            let sc = &mut self.pair_scratch;
            let moments = p.moment_law;
            let (akr, aktw) = (p.rolling_stiffness_factor, p.twisting_stiffness_factor);
            c.state
                .par_chunks_mut(CONTACT_CHUNK)
                .zip(c.output.par_chunks_mut(CONTACT_CHUNK))
                .zip(c.moment_n_m.par_chunks_mut(CONTACT_CHUNK))
                .zip(sc.event.par_chunks_mut(CONTACT_CHUNK))
                .zip(sc.event_forces.par_chunks_mut(CONTACT_CHUNK))
                .zip(sc.stats.par_iter_mut())
                .enumerate()
                .for_each(|(ch, (((((st, out), mom), ev), evf), stat))| {
                    let base = ch * CONTACT_CHUNK;
                    let mut acc = ChunkStats::default();
                    for k in 0..st.len() {
                        let (i, j) = (b1[base + k] as usize, b2[base + k] as usize);
                        if zone_on && asleep[sp.clump[i] as usize] && asleep[sp.clump[j] as usize] {
                            let (ri, rj) = (sp.radius_m[i], sp.radius_m[j]);
                            let kn = 2.0 * e * ri * rj / (ri + rj);
                            acc.elastic_j += frozen_elastic(&st[k], &out[k], kn);
                            if moments && st[k].flags & FLAG_BONDED != 0 {
                                let ks = ratio * kn;
                                let kr = akr * ri * rj * ks;
                                let ktw = aktw * ri * rj * ks;
                                let n = v3(st[k].normal);
                                let m = v3(mom[k]);
                                let mt = n.dot(&m) * n;
                                let mb = m - mt;
                                if kr > 0.0 {
                                    acc.elastic_j += 0.5 * mb.norm_squared() / kr;
                                }
                                if ktw > 0.0 {
                                    acc.elastic_j += 0.5 * mt.norm_squared() / ktw;
                                }
                            }
                            ev[k] = 0;
                            continue;
                        }
                        let xi = sp.position_m[i];
                        let (ri, rj) = (sp.radius_m[i], sp.radius_m[j]);
                        let d = img.delta(sp.position_m[j] - xi);
                        // Image of j next to i (j itself without a periodic cell).
                        let xj = if periodic { xi + d } else { sp.position_m[j] };
                        let dist2 = d.norm_squared();
                        let s = &mut st[k];
                        let active = s.flags & FLAG_ACTIVE != 0;
                        let reach = ri + rj - s.reference_overlap_m;
                        if !active && dist2 >= reach * reach {
                            out[k] = ContactOutput::default();
                            ev[k] = 0;
                            continue;
                        }
                        let dist = dist2.sqrt();
                        if dist <= 1e-12 * (ri + rj) {
                            // Coincident centres: no defined normal; carry no force this step.
                            out[k] = ContactOutput::default();
                            ev[k] = 0;
                            continue;
                        }
                        let inv_dist = 1.0 / dist;
                        let n = d * inv_dist;
                        let un = ri + rj - dist;
                        let n_prev = if active { v3(s.normal) } else { n };
                        if !active {
                            let keep = s.reference_overlap_m;
                            *s = ContactState::default();
                            s.reference_overlap_m = keep;
                        }
                        let wi = w_clump[sp.clump[i] as usize];
                        let wj = w_clump[sp.clump[j] as usize];
                        let vi = sp.velocity_m_s[i];
                        let vj = sp.velocity_m_s[j];
                        let alpha = if ratchet { (ri + rj) * inv_dist } else { 1.0 };
                        let v12 = if ratchet {
                            alpha * (vj - vi) - wj.cross(&(rj * n)) - wi.cross(&(ri * n))
                        } else {
                            let cpt = xi + (ri - 0.5 * un) * n;
                            (vj + wj.cross(&(cpt - xj))) - (vi + wi.cross(&(cpt - xi)))
                        };
                        let kn = 2.0 * e * ri * rj / (ri + rj);
                        let kin = ContactKinematics {
                            normal: n,
                            overlap_m: un,
                            shear_increment_m: (v12 - n.dot(&v12) * n) * dt,
                            frame_rotation: n_prev.cross(&n),
                            twist_rotation: (0.5 * dt * n.dot(&(wi + wj))) * n,
                            normal_stiffness_n_m: kn,
                            shear_stiffness_n_m: ratio * kn,
                            friction_coefficient: mu,
                        };
                        let r: LawOutput = law.evaluate(&kin, s);
                        out[k] = ContactOutput {
                            force_n: r.force_n.into(),
                            overlap_m: un,
                            normal_cross_force_n: n.cross(&r.force_n).into(),
                        };
                        ev[k] = r.event as u8;
                        if r.event != ContactEvent::None {
                            evf[k] = [r.event_normal_force_n, r.event_shear_force_n];
                            acc.events += 1;
                        }
                        if moments {
                            // Incremental Yade moment law on intact bonds: rotate the stored
                            // moment with the contact frame, then M ← M − kr Δθ_b − ktw Δθ_tw.
                            let ks = ratio * kn;
                            let kr = akr * ri * rj * ks;
                            let ktw = aktw * ri * rj * ks;
                            let mut m = v3(mom[k]);
                            let split = |m: &V3| {
                                let tw = n.dot(m) * n;
                                (*m - tw, tw)
                            };
                            if s.flags & FLAG_BONDED != 0 {
                                m -= m.cross(&kin.frame_rotation);
                                m -= m.cross(&kin.twist_rotation);
                                let dth = (wj - wi) * dt;
                                let (db, dtw) = split(&dth);
                                m -= kr * db + ktw * dtw;
                                let (mb, mt) = split(&m);
                                if kr > 0.0 {
                                    acc.elastic_j += 0.5 * mb.norm_squared() / kr;
                                }
                                if ktw > 0.0 {
                                    acc.elastic_j += 0.5 * mt.norm_squared() / ktw;
                                }
                                mom[k] = m.into();
                            } else if mom[k] != [0.0; 3] {
                                let (mb, mt) = split(&m);
                                if kr > 0.0 {
                                    acc.released_j += 0.5 * mb.norm_squared() / kr;
                                }
                                if ktw > 0.0 {
                                    acc.released_j += 0.5 * mt.norm_squared() / ktw;
                                }
                                mom[k] = [0.0; 3];
                            }
                        }
                        acc.elastic_j += r.elastic_j;
                        acc.friction_j += r.friction_dissipated_j;
                        acc.released_j += r.released_j;
                    }
                    *stat = acc;
                });
        }
        {
            let walls = &state.walls;
            let probe = state.probe.as_ref();
            let (mu_w, mu_p) = (p.wall_friction_coefficient, p.probe_friction_coefficient);
            let c = &mut state.boundary_contacts;
            let (b1, b2) = (&c.body1, &c.body2);
            let sc = &mut self.bnd_scratch;
            c.state
                .par_chunks_mut(CONTACT_CHUNK)
                .zip(c.output.par_chunks_mut(CONTACT_CHUNK))
                .zip(sc.event.par_chunks_mut(CONTACT_CHUNK))
                .zip(sc.stats.par_iter_mut())
                .enumerate()
                .for_each(|(ch, (((st, out), ev), stat))| {
                    let base = ch * CONTACT_CHUNK;
                    let mut acc = ChunkStats::default();
                    for k in 0..st.len() {
                        let s_idx = b1[base + k] as usize;
                        let x = sp.position_m[s_idx];
                        let r = sp.radius_m[s_idx];
                        if zone_on && asleep[sp.clump[s_idx] as usize] {
                            if let BoundaryBody::Wall(w) = BoundaryBody::from_code(b2[base + k]) {
                                if walls
                                    .get(w as usize)
                                    .is_some_and(|wall| wall.velocity_m_s == V3::zeros())
                                {
                                    acc.elastic_j += frozen_elastic(&st[k], &out[k], e * r);
                                    ev[k] = 0;
                                    continue;
                                }
                            }
                        }
                        // A body removed by the caller since the last rebuild: no force.
                        let geom = match BoundaryBody::from_code(b2[base + k]) {
                            BoundaryBody::Wall(w) => walls.get(w as usize).map(|wall| {
                                (
                                    wall.signed_distance(&x),
                                    wall.normal,
                                    wall.velocity_m_s,
                                    mu_w,
                                )
                            }),
                            BoundaryBody::Probe => probe.map(|pr| {
                                let q = pr.surface_point(&img.near(&x, &pr.tip_position_m));
                                (q.signed_distance_m, q.normal, pr.velocity_m_s, mu_p)
                            }),
                        };
                        let Some((sd, n, vb, mu_b)) = geom else {
                            st[k] = ContactState::default();
                            out[k] = ContactOutput::default();
                            ev[k] = 0;
                            continue;
                        };
                        let s = &mut st[k];
                        let active = s.flags & FLAG_ACTIVE != 0;
                        let un = r - sd;
                        if !active && un <= 0.0 {
                            out[k] = ContactOutput::default();
                            ev[k] = 0;
                            continue;
                        }
                        let n_prev = if active { v3(s.normal) } else { n };
                        if !active {
                            *s = ContactState::default();
                        }
                        let ws = w_clump[sp.clump[s_idx] as usize];
                        let arm = -(r - 0.5 * un) * n;
                        let v12 = sp.velocity_m_s[s_idx] + ws.cross(&arm) - vb;
                        let kn = e * r;
                        let kin = ContactKinematics {
                            normal: n,
                            overlap_m: un,
                            shear_increment_m: (v12 - n.dot(&v12) * n) * dt,
                            frame_rotation: n_prev.cross(&n),
                            twist_rotation: (0.5 * dt * n.dot(&ws)) * n,
                            normal_stiffness_n_m: kn,
                            shear_stiffness_n_m: ratio * kn,
                            friction_coefficient: mu_b,
                        };
                        let res = law.evaluate(&kin, s);
                        out[k] = ContactOutput {
                            force_n: res.force_n.into(),
                            overlap_m: un,
                            normal_cross_force_n: n.cross(&res.force_n).into(),
                        };
                        ev[k] = res.event as u8;
                        acc.elastic_j += res.elastic_j;
                        acc.friction_j += res.friction_dissipated_j;
                        acc.released_j += res.released_j;
                    }
                    *stat = acc;
                });
        }
    }

    fn accumulate(&mut self, state: &mut State) {
        let moments = self.params.moment_law;
        let sp = &state.spheres;
        let c = &state.contacts;
        let b = &state.boundary_contacts;
        let (by_i, by_j, by_j_list, bnd) = (
            &self.by_i_start,
            &self.by_j_start,
            &self.by_j_list,
            &self.bnd_start,
        );
        self.sphere_force
            .par_chunks_mut(BODY_CHUNK)
            .zip(self.sphere_torque.par_chunks_mut(BODY_CHUNK))
            .enumerate()
            .for_each(|(ch, (fo, to))| {
                for k in 0..fo.len() {
                    let s = ch * BODY_CHUNK + k;
                    let r = sp.radius_m[s];
                    let mut f = V3::zeros();
                    let mut t = V3::zeros();
                    for o in &c.output[by_i[s] as usize..by_i[s + 1] as usize] {
                        // Force −F at arm (r − u_n/2) n.
                        f -= v3(o.force_n);
                        t -= (r - 0.5 * o.overlap_m) * v3(o.normal_cross_force_n);
                    }
                    for &idx in &by_j_list[by_j[s] as usize..by_j[s + 1] as usize] {
                        let o = &c.output[idx as usize];
                        // Force +F at arm −(r − u_n/2) n.
                        f += v3(o.force_n);
                        t -= (r - 0.5 * o.overlap_m) * v3(o.normal_cross_force_n);
                    }
                    if moments {
                        // Bond moments: −M on body 1, +M on body 2.
                        for m in &c.moment_n_m[by_i[s] as usize..by_i[s + 1] as usize] {
                            t -= v3(*m);
                        }
                        for &idx in &by_j_list[by_j[s] as usize..by_j[s + 1] as usize] {
                            t += v3(c.moment_n_m[idx as usize]);
                        }
                    }
                    for o in &b.output[bnd[s] as usize..bnd[s + 1] as usize] {
                        f += v3(o.force_n);
                        t -= (r - 0.5 * o.overlap_m) * v3(o.normal_cross_force_n);
                    }
                    fo[k] = f;
                    to[k] = t;
                }
            });
        let (sf, stq) = (&self.sphere_force, &self.sphere_torque);
        let cl = &mut state.clumps;
        let first = &cl.first_sphere;
        let pos = &cl.position_m;
        cl.force_n
            .par_iter_mut()
            .zip(cl.torque_n_m.par_iter_mut())
            .enumerate()
            .for_each(|(ci, (f, t))| {
                let mut fs = V3::zeros();
                let mut ts = V3::zeros();
                for s in first[ci] as usize..first[ci + 1] as usize {
                    fs += sf[s];
                    ts += stq[s] + (sp.position_m[s] - pos[ci]).cross(&sf[s]);
                }
                *f = fs;
                *t = ts;
            });
    }

    fn integrate(&mut self, state: &mut State) -> ClumpChunkStats {
        let zone_on = self.params.active_zone;
        let zs = self.zone_settings(state);
        let img = Imager::from(state.periodic.as_ref());
        let p = &self.params;
        let dt = state.time_step_s;
        let lambda = p.damping;
        let g = v3(p.gravity_m_s2);
        let g_norm = g.norm();
        let (asleep, calm) = if zone_on {
            (&mut state.sleep.asleep, &mut state.sleep.calm_steps)
        } else {
            (&mut self.off_asleep, &mut self.off_calm)
        };
        let spheres = &state.spheres;
        let cl = &mut state.clumps;
        // Radius of the clump's bounding sphere about its centre of mass [m].
        let extent = |c: usize| -> f64 {
            let (a, b) = (cl.first_sphere[c] as usize, cl.first_sphere[c + 1] as usize);
            (a..b)
                .map(|s| spheres.offset_body_m[s].norm() + spheres.radius_m[s])
                .fold(0.0, f64::max)
        };
        cl.position_m
            .par_chunks_mut(BODY_CHUNK)
            .zip(cl.orientation.par_chunks_mut(BODY_CHUNK))
            .zip(cl.velocity_m_s.par_chunks_mut(BODY_CHUNK))
            .zip(cl.angular_momentum_kg_m2_s.par_chunks_mut(BODY_CHUNK))
            .zip(cl.angular_velocity_rad_s.par_chunks_mut(BODY_CHUNK))
            .zip(self.clump_rot.par_chunks_mut(BODY_CHUNK))
            .zip(self.clump_stats.par_iter_mut())
            .zip(asleep.par_chunks_mut(BODY_CHUNK))
            .zip(calm.par_chunks_mut(BODY_CHUNK))
            .zip(self.clump_skipped.par_chunks_mut(BODY_CHUNK))
            .enumerate()
            .for_each(
                |(ch, (((((((((x, q), v), l), w), rot), stat), sleeping), calm), skipped))| {
                    let mut acc = ClumpChunkStats::default();
                    for k in 0..x.len() {
                        let c = ch * BODY_CHUNK + k;
                        let f = cl.force_n[c];
                        let t = cl.torque_n_m[c];
                        skipped[k] = false;
                        if cl.kinematic[c] {
                            acc.kinematic_j -= (f.dot(&v[k]) + t.dot(&w[k])) * dt;
                            x[k] += v[k] * dt;
                            q[k] = UnitQuaternion::from_scaled_axis(w[k] * dt) * q[k];
                            rot[k] = *q[k].to_rotation_matrix().matrix();
                            continue;
                        }
                        let m = cl.mass_kg[c];
                        let inertia = cl.principal_inertia_kg_m2[c];
                        // Active zone: extent, force threshold, wake check of a sleeping clump.
                        let (ext, thr) = if zone_on {
                            (extent(c), zs.force_n.unwrap_or(0.1 * m * g_norm))
                        } else {
                            (0.0, 0.0)
                        };
                        if zone_on && sleeping[k] {
                            let near = zs.tip.is_some_and(|tip| {
                                probe_distance(&img.near(&x[k], &tip), &tip) - ext <= zs.radius_m
                            });
                            let f_net = f + m * g;
                            if near || f_net.norm() > 2.0 * thr || t.norm() > 2.0 * thr * ext {
                                sleeping[k] = false;
                                calm[k] = 0;
                                acc.wakes += 1;
                            } else {
                                skipped[k] = true;
                                acc.asleep += 1;
                                continue;
                            }
                        }
                        // Translation: a = F/m + g, Cundall damping per component.
                        let a0 = f / m + g;
                        let mut a = a0;
                        for d in 0..3 {
                            a[d] *= 1.0 - lambda * sign(a[d] * (v[k][d] + 0.5 * dt * a[d]));
                        }
                        let v_new = v[k] + dt * a;
                        let vbar = 0.5 * (v[k] + v_new);
                        acc.damping_j -= m * (a - a0).dot(&vbar) * dt;
                        acc.gravity_j += m * g.dot(&vbar) * dt;
                        let kinetic_translation_j = 0.5 * m * vbar.norm_squared();
                        acc.kinetic_j += kinetic_translation_j;
                        acc.max_speed2 = acc.max_speed2.max(v_new.norm_squared());
                        v[k] = v_new;
                        x[k] += dt * v_new;
                        // Rotation.
                        let imax = inertia.max();
                        let isotropic = imax - inertia.min() <= 1e-12 * imax;
                        let w_old = w[k];
                        let mut td = t;
                        if isotropic {
                            let alpha = t / imax;
                            for d in 0..3 {
                                td[d] *= 1.0
                                    - lambda * sign(alpha[d] * (w_old[d] + 0.5 * dt * alpha[d]));
                            }
                        } else {
                            for d in 0..3 {
                                td[d] *= 1.0 - lambda * sign(t[d] * w_old[d]);
                            }
                        }
                        let l_old = l[k];
                        let l_new = l_old + dt * td;
                        let (q_new, w_new) = if isotropic {
                            let w_new = l_new / imax;
                            (UnitQuaternion::from_scaled_axis(w_new * dt) * q[k], w_new)
                        } else {
                            free_rotation(&q[k], &l_new, &inertia, dt)
                        };
                        let wbar = 0.5 * (w_old + w_new);
                        acc.damping_j -= (td - t).dot(&wbar) * dt;
                        let kinetic_rotation_j = 0.25 * (l_old + l_new).dot(&wbar);
                        acc.kinetic_j += kinetic_rotation_j;
                        l[k] = l_new;
                        w[k] = w_new;
                        q[k] = q_new;
                        rot[k] = *q_new.to_rotation_matrix().matrix();
                        if zone_on {
                            let far = zs.tip.is_none_or(|tip| {
                                probe_distance(&img.near(&x[k], &tip), &tip) - ext > zs.radius_m
                            });
                            let f_net = f + m * g;
                            let calm_now = far
                                && v_new.norm() + w_new.norm() * ext < zs.speed_m_s
                                && f_net.norm() < thr
                                && t.norm() < thr * ext;
                            if !calm_now {
                                calm[k] = 0;
                            } else if calm[k] + 1 >= zs.steps {
                                // Fall asleep: stop the remaining slow motion; its kinetic energy
                                // is booked as frozen.
                                calm[k] = 0;
                                sleeping[k] = true;
                                acc.sleeps += 1;
                                acc.asleep += 1;
                                acc.frozen_kinetic_j += kinetic_translation_j + kinetic_rotation_j;
                                v[k] = V3::zeros();
                                l[k] = V3::zeros();
                                w[k] = V3::zeros();
                            } else {
                                calm[k] += 1;
                            }
                        }
                        if !(x[k].iter().all(|z| z.is_finite())
                            && v_new.iter().all(|z| z.is_finite())
                            && w_new.iter().all(|z| z.is_finite()))
                        {
                            acc.non_finite = true;
                        }
                    }
                    *stat = acc;
                },
            );
        // Members.
        let rot = &self.clump_rot;
        let skipped = &self.clump_skipped;
        let (cpos, cvel, cw) = (&cl.position_m, &cl.velocity_m_s, &cl.angular_velocity_rad_s);
        let sp = &mut state.spheres;
        let (clump, off) = (&sp.clump, &sp.offset_body_m);
        sp.position_m
            .par_iter_mut()
            .zip(sp.velocity_m_s.par_iter_mut())
            .enumerate()
            .for_each(|(s, (x, v))| {
                let c = clump[s] as usize;
                if zone_on && skipped[c] {
                    // Asleep: at rest where it fell asleep (velocity zero).
                    return;
                }
                let arm = rot[c] * off[s];
                *x = cpos[c] + arm;
                *v = cvel[c] + cw[c].cross(&arm);
            });
        let mut tot = ClumpChunkStats::default();
        for s in &self.clump_stats {
            tot.kinetic_j += s.kinetic_j;
            tot.damping_j += s.damping_j;
            tot.gravity_j += s.gravity_j;
            tot.kinematic_j += s.kinematic_j;
            tot.max_speed2 = tot.max_speed2.max(s.max_speed2);
            tot.non_finite |= s.non_finite;
            tot.frozen_kinetic_j += s.frozen_kinetic_j;
            tot.asleep += s.asleep;
            tot.sleeps += s.sleeps;
            tot.wakes += s.wakes;
        }
        if zone_on {
            state.energy.frozen_kinetic_j += tot.frozen_kinetic_j;
            state.sleep.asleep_count = tot.asleep;
            state.sleep.sleep_events += tot.sleeps;
            state.sleep.wake_events += tot.wakes;
        }
        tot
    }

    fn bookkeeping(&mut self, state: &mut State, stats: ClumpChunkStats) -> Result<(), DemError> {
        let dt = state.time_step_s;
        // Events and contact energies, in list order.
        let mut elastic = 0.0;
        for (ch, st) in self.pair_scratch.stats.iter().enumerate() {
            elastic += st.elastic_j;
            state.energy.friction_dissipated_j += st.friction_j;
            state.energy.released_at_deletion_j += st.released_j;
            if st.events > 0 {
                let a = ch * CONTACT_CHUNK;
                let b = (a + CONTACT_CHUNK).min(state.contacts.len());
                for k in a..b {
                    let code = self.pair_scratch.event[k];
                    let mode = match code {
                        1 => BreakMode::Tension,
                        2 => BreakMode::Shear,
                        _ => continue,
                    };
                    let [fnorm, fs] = self.pair_scratch.event_forces[k];
                    state.bond_breaks.push(BondBreak {
                        time_s: state.time_s,
                        step: state.step_count,
                        sphere_a: state.contacts.body1[k],
                        sphere_b: state.contacts.body2[k],
                        mode,
                        normal_force_n: fnorm,
                        shear_force_n: fs,
                    });
                }
            }
        }
        for st in &self.bnd_scratch.stats {
            elastic += st.elastic_j;
            state.energy.friction_dissipated_j += st.friction_j;
            state.energy.released_at_deletion_j += st.released_j;
        }
        // Forces on the kinematic boundaries (reaction of the spheres), in list order.
        let mut probe_f = V3::zeros();
        let mut probe_t = V3::zeros();
        let mut wall_f = vec![V3::zeros(); state.walls.len()];
        let b = &state.boundary_contacts;
        let img = Imager::from(state.periodic.as_ref());
        let tip = state
            .probe
            .as_ref()
            .map(|p| p.tip_position_m)
            .unwrap_or_default();
        for k in 0..b.len() {
            let o = &b.output[k];
            if o.force_n == [0.0; 3] {
                continue;
            }
            let f = -v3(o.force_n);
            match BoundaryBody::from_code(b.body2[k]) {
                BoundaryBody::Probe => {
                    let s = b.body1[k] as usize;
                    let r = state.spheres.radius_m[s];
                    let cpt = img.near(&state.spheres.position_m[s], &tip)
                        - (r - 0.5 * o.overlap_m) * v3(b.state[k].normal);
                    probe_f += f;
                    probe_t += (cpt - tip).cross(&f);
                }
                BoundaryBody::Wall(w) => {
                    if let Some(x) = wall_f.get_mut(w as usize) {
                        *x += f;
                    }
                }
            }
        }
        // Note: sphere positions are already at t + dt here; the probe torque arm uses them
        // (difference O(dt·v)); forces are exact.
        let mut probe_work = 0.0;
        if let Some(p) = state.probe.as_mut() {
            probe_work = -probe_f.dot(&p.velocity_m_s) * dt;
            p.force_n = probe_f.into();
            p.torque_n_m = probe_t.into();
            p.tip_position_m += p.velocity_m_s * dt;
        }
        let mut wall_work = 0.0;
        for (w, f) in state.walls.iter_mut().zip(&wall_f) {
            wall_work -= f.dot(&w.velocity_m_s) * dt;
            w.force_n = (*f).into();
            w.point_m += w.velocity_m_s * dt;
        }
        let en = &mut state.energy;
        en.elastic_j = elastic;
        en.kinetic_j = stats.kinetic_j;
        en.damping_dissipated_j += stats.damping_j;
        en.gravity_work_j += stats.gravity_j;
        en.kinematic_work_j += stats.kinematic_j;
        en.probe_work_j += probe_work;
        en.wall_work_j += wall_work;
        if state.step_count == 0 {
            en.initial_residual_j = en.residual_j();
        }
        if state.probe_log_interval_steps > 0
            && state
                .step_count
                .is_multiple_of(state.probe_log_interval_steps)
        {
            if let Some(p) = &state.probe {
                state.probe_log.push(ProbeSample {
                    time_s: state.time_s,
                    tip_z_m: p.tip_position_m.z - p.velocity_m_s.z * dt,
                    force_n: p.force_n,
                });
            }
        }
        state.time_s += dt;
        state.step_count += 1;
        // Watchdog.
        let every = self.params.watchdog_interval_steps;
        if stats.non_finite {
            return Err(self.blow_up(state, "non-finite position or velocity".into()));
        }
        if every > 0 && state.step_count.is_multiple_of(every) {
            let vmax = stats.max_speed2.sqrt();
            if vmax > self.max_speed_m_s {
                return Err(self.blow_up(
                    state,
                    format!(
                        "a clump moves at {vmax:.3e} m/s, above the watchdog limit {:.3e} m/s",
                        self.max_speed_m_s
                    ),
                ));
            }
            let en = &state.energy;
            let growth = en.residual_j() - en.initial_residual_j;
            // Energy that legitimately entered: initial mechanical energy and work inputs. A
            // stable run keeps the residual within O(dt²) of its start; a blow-up creates energy
            // from nothing, exponentially.
            let legit = en.initial_residual_j.abs()
                + en.gravity_work_j.abs()
                + en.probe_work_j.abs()
                + en.wall_work_j.abs()
                + en.kinematic_work_j.abs();
            // Absolute floor: round-off when almost no energy has entered yet (a sample at rest,
            // no gravity, probe not in contact) must not count as a blow-up. 1e-9 of the kinetic
            // energy of all clumps moving at the watchdog speed is far below any real blow-up.
            let dynamic_mass_kg: f64 = (0..state.clumps.len())
                .filter(|&c| !state.clumps.kinematic[c])
                .map(|c| state.clumps.mass_kg[c])
                .sum();
            let floor_j = 1e-9 * 0.5 * dynamic_mass_kg * self.max_speed_m_s * self.max_speed_m_s;
            if growth > floor_j && growth > ENERGY_GROWTH_FACTOR * legit {
                return Err(self.blow_up(
                    state,
                    format!(
                        "mechanical energy grew by {growth:.3e} J without work input (initial energy + work in: {legit:.3e} J)"
                    ),
                ));
            }
        }
        Ok(())
    }

    fn blow_up(&self, state: &State, symptom: String) -> DemError {
        let est = self.critical_time_step(state);
        let dt = state.time_step_s;
        let mut max_rel_overlap: f64 = 0.0;
        for k in 0..state.contacts.len() {
            if state.contacts.state[k].flags & FLAG_ACTIVE != 0 {
                let (i, j) = (
                    state.contacts.body1[k] as usize,
                    state.contacts.body2[k] as usize,
                );
                let r = state.spheres.radius_m[i].min(state.spheres.radius_m[j]);
                let o = state.contacts.output[k].overlap_m
                    - state.contacts.state[k].reference_overlap_m;
                max_rel_overlap = max_rel_overlap.max(o / r);
            }
        }
        let diagnosis = if dt > est.critical_s || dt.is_nan() {
            format!(
                "the time step {dt:e} s is above the critical step {:e} s; {}",
                est.critical_s,
                self.timestep_diagnosis(state, &est)
            )
        } else if max_rel_overlap > 0.1 {
            format!(
                "elastic overlaps reach {:.0} % of a sphere radius: the packing starts (or became) heavily overlapping or the load is far too high for young_modulus_pa; relax the initial packing, bond overlapping pairs (bonds start force-free) or raise young_modulus_pa",
                100.0 * max_rel_overlap
            )
        } else {
            "energy is injected faster than it is dissipated: a kinematic body (probe, wall, kinematic clump) moves too fast, or damping is 0 with an unstable configuration; lower the prescribed speeds or time_step_safety".to_string()
        };
        DemError::BlowUp {
            step: state.step_count,
            time_s: state.time_s,
            symptom,
            diagnosis,
        }
    }
}
