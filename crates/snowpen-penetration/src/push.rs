//! The push driver: the one loop that moves the probe through a scene.
//!
//! [`Push`] owns the DEM state of an assembled [`Scene`] and runs its two phases:
//! 1. settling under gravity for `settle_time_s` with the probe at rest (skipped when 0); the
//!    probe is then re-placed `start_gap_m` above the surface under it on the settled sample;
//! 2. the push at `probe_speed_m_per_s` until the tip is `target_depth_m` below that surface
//!    ([`crate::surface`]).
//!
//! What is done with the run is up to a [`PushObserver`]: the force log, snapshots, checkpoints
//! and progress bars of [`crate::run_penetration`] are observers, and so is the in-memory force
//! record of a study. The driver's own counters ([`PushProgress`]) are what a checkpoint must
//! keep to resume the run bit for bit.

use crate::assemble::Scene;
use crate::cost::{CostEstimate, CALIBRATION_MIN_S, CALIBRATION_MIN_STEPS};
use crate::forcelog::ForceRecord;
use crate::surface::surface_under_probe_z_m;
use crate::{SceneError, ValidSceneParams};
use serde::{Deserialize, Serialize};
use snowpen_dem::{Solver, State};
use std::time::Instant;

/// The counters of a push run: enough, with the DEM state, to resume it exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PushProgress {
    /// False while settling; absent in checkpoints written before settling was resumable,
    /// which were all taken during the push.
    #[serde(default = "settle_done_default")]
    pub settle_done: bool,
    /// Steps of the settling phase done.
    pub settle_steps: u64,
    /// Steps of the push done.
    pub push_steps: u64,
    /// Clump positions at the start of the push [m].
    pub initial_clump_m: Vec<[f64; 3]>,
    /// Sphere centres [m] and radii [m] at the start of the push.
    pub initial_spheres: Vec<([f64; 3], f64)>,
    /// Snow surface under the probe, depth 0 of the push [m] (found again after settling).
    pub surface_z_m: f64,
    /// Sample top (highest sphere top anywhere) [m] (found again after settling).
    pub sample_top_z_m: f64,
    /// Simulated time at the start of the push [s].
    pub push_start_time_s: f64,
    /// Critical time step estimate at the start [s].
    pub critical_time_step_s: f64,
    /// The body that sets the critical step (None: no stiffness anywhere).
    #[serde(default)]
    pub time_step_limit: Option<TimeStepLimit>,
    /// The earlier, conservative estimate at the start (every Verlet candidate and a virtual
    /// probe contact on every sphere counted) [s], for comparison (0 in older checkpoints).
    #[serde(default)]
    pub critical_time_step_every_candidate_s: f64,
    /// Settling steps in total, fixed when settling starts and recomputed from the time left
    /// when the solver lowers the step (None: not started, or an older checkpoint).
    #[serde(default)]
    pub settle_step_total: Option<u64>,
    /// Tip depth of the first non-zero probe force [m] (None: not yet touched).
    pub first_contact_depth_m: Option<f64>,
    /// Wall-clock time of the DEM steps over all resumed parts [s].
    pub wall_time_s: f64,
    /// CPU time of the DEM steps over all resumed parts, summed over the threads of the pool
    /// that ran them [s] (None: unknown, from a checkpoint written before it was recorded, or
    /// no thread CPU clock).
    #[serde(default)]
    pub cpu_time_s: Option<f64>,
}

/// The clump that sets the critical time step, described so that a user sees what sets the
/// cost of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimeStepLimit {
    /// Packing clump id.
    pub clump_id: u32,
    /// Stack copy of the clump.
    pub copy: u32,
    /// Clump mass [kg].
    pub mass_kg: f64,
    /// Radius of an ice sphere (917 kg/m³) of the clump's mass [m].
    pub ice_equivalent_radius_m: f64,
    /// Member spheres.
    pub spheres: usize,
    /// Smallest and largest member sphere radius [m].
    pub sphere_radius_range_m: [f64; 2],
    /// Which stiffness sets the step: "translation" (contact stiffness over the mass) or
    /// "rotation" (rotational stiffness over the least principal moment).
    pub mode: String,
}

/// A change of the time step during the run, with the clump that forced it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimeStepChangeReport {
    /// DEM step count at the change.
    pub step: u64,
    /// Simulated time [s].
    pub time_s: f64,
    /// Step before [s].
    pub from_s: f64,
    /// Step after [s].
    pub to_s: f64,
    /// The critical-step estimate that forced it [s].
    pub critical_s: f64,
    /// The clump that set that estimate.
    pub limit: Option<TimeStepLimit>,
}

impl TimeStepChangeReport {
    /// The solver's changes of `state`, described with the scene's clump ids.
    pub fn all(scene: &Scene, state: &State) -> Vec<Self> {
        state
            .time_step_changes
            .iter()
            .map(|ch| Self {
                step: ch.step,
                time_s: ch.time_s,
                from_s: ch.from_s,
                to_s: ch.to_s,
                critical_s: ch.critical_s,
                limit: ch.limiting_clump.and_then(|c| {
                    TimeStepLimit::describe(scene, state, c as usize, ch.limited_by_rotation)
                }),
            })
            .collect()
    }
}

impl TimeStepLimit {
    fn of(scene: &Scene, state: &State, est: &snowpen_dem::TimeStepEstimate) -> Option<Self> {
        Self::describe(
            scene,
            state,
            est.limiting_clump? as usize,
            est.limited_by_rotation,
        )
    }

    fn describe(scene: &Scene, state: &State, c: usize, by_rotation: bool) -> Option<Self> {
        if c >= state.clumps.len() || c >= scene.clump_ids.len() {
            return None;
        }
        let cl = &state.clumps;
        let (a, b) = (cl.first_sphere[c] as usize, cl.first_sphere[c + 1] as usize);
        let radii = &state.spheres.radius_m[a..b];
        let mass = cl.mass_kg[c];
        Some(Self {
            clump_id: scene.clump_ids[c],
            copy: scene.clump_copy[c],
            mass_kg: mass,
            ice_equivalent_radius_m: (3.0 * mass / (4.0 * std::f64::consts::PI * 917.0)).cbrt(),
            spheres: b - a,
            sphere_radius_range_m: [
                radii.iter().copied().fold(f64::INFINITY, f64::min),
                radii.iter().copied().fold(0.0, f64::max),
            ],
            mode: if by_rotation {
                "rotation"
            } else {
                "translation"
            }
            .into(),
        })
    }
}

fn settle_done_default() -> bool {
    true
}

/// What an observer asks for before a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Pause {
    /// Go on.
    No,
    /// Take a checkpoint ([`PushObserver::checkpoint`]), then go on.
    Checkpoint,
    /// Take a checkpoint and stop this call; the run is unfinished.
    Stop,
}

/// The cost calibration of a call in progress.
struct Calibration {
    /// The estimate before the first step.
    before: CostEstimate,
    /// Started at step `from_step` of the call.
    clock: Instant,
    /// 0, or 1 once the first step (one-off work) is left out.
    from_step: u64,
}

/// Watches a [`Push`]; every method has a do-nothing default.
pub trait PushObserver {
    /// A phase (`"settling"`, `"penetration"`) begins: `total` steps, `done` of them already
    /// done by an earlier, resumed call.
    fn begin(&mut self, _phase: &str, _total: u64, _done: u64) {}
    /// A step of the current phase is done; `steps` is the phase's count so far.
    fn stepped(&mut self, _steps: u64) {}
    /// Before each step: whether to checkpoint or stop. `steps_this_call` counts the steps of
    /// this call of [`Push::run`] (settling and push together).
    fn pause(&mut self, _steps_this_call: u64) -> Pause {
        Pause::No
    }
    /// The cost of the run: once before the first step (counts and memory), once the cost per
    /// sphere-step is measured ([`crate::cost`]). An error refuses the run.
    fn estimate(&mut self, _push: &Push, _estimate: &CostEstimate) -> Result<(), SceneError> {
        Ok(())
    }
    /// Save what is needed to resume from the current state.
    fn checkpoint(&mut self, _push: &Push) -> Result<(), SceneError> {
        Ok(())
    }
    /// The push phase starts (after settling, or on resuming a run that had finished it).
    fn push_started(&mut self, _push: &Push) -> Result<(), SceneError> {
        Ok(())
    }
    /// Before each push step and once after the last, with the tip depth below the top [m].
    fn at_depth(&mut self, _push: &Push, _depth_m: f64) -> Result<(), SceneError> {
        Ok(())
    }
    /// After each push step, with the probe force of that step.
    fn pushed(&mut self, _push: &Push, _record: &ForceRecord) -> Result<(), SceneError> {
        Ok(())
    }
}

/// Several observers, called in order; the strongest [`Pause`] wins.
impl PushObserver for [&mut dyn PushObserver] {
    fn begin(&mut self, phase: &str, total: u64, done: u64) {
        self.iter_mut().for_each(|o| o.begin(phase, total, done));
    }
    fn stepped(&mut self, steps: u64) {
        self.iter_mut().for_each(|o| o.stepped(steps));
    }
    fn pause(&mut self, steps_this_call: u64) -> Pause {
        self.iter_mut()
            .map(|o| o.pause(steps_this_call))
            .max()
            .unwrap_or(Pause::No)
    }
    fn estimate(&mut self, push: &Push, estimate: &CostEstimate) -> Result<(), SceneError> {
        self.iter_mut().try_for_each(|o| o.estimate(push, estimate))
    }
    fn checkpoint(&mut self, push: &Push) -> Result<(), SceneError> {
        self.iter_mut().try_for_each(|o| o.checkpoint(push))
    }
    fn push_started(&mut self, push: &Push) -> Result<(), SceneError> {
        self.iter_mut().try_for_each(|o| o.push_started(push))
    }
    fn at_depth(&mut self, push: &Push, depth_m: f64) -> Result<(), SceneError> {
        self.iter_mut().try_for_each(|o| o.at_depth(push, depth_m))
    }
    fn pushed(&mut self, push: &Push, record: &ForceRecord) -> Result<(), SceneError> {
        self.iter_mut().try_for_each(|o| o.pushed(push, record))
    }
}

/// Sphere centres [m] and radii [m] of a state.
pub fn spheres_of(state: &State) -> Vec<([f64; 3], f64)> {
    let s = &state.spheres;
    s.position_m
        .iter()
        .zip(&s.radius_m)
        .map(|(p, r)| ([p[0], p[1], p[2]], *r))
        .collect()
}

/// Clump positions [m] of a state.
pub fn clump_positions(state: &State) -> Vec<[f64; 3]> {
    state
        .clumps
        .position_m
        .iter()
        .map(|c| [c[0], c[1], c[2]])
        .collect()
}

/// The settling and push phases of a scene (see the module doc).
pub struct Push {
    /// The assembled scene (its `state` is moved into [`Push::state`]).
    pub scene: Scene,
    /// The DEM state.
    pub state: State,
    /// The counters.
    pub progress: PushProgress,
    solver: Solver,
    settle_time_s: f64,
    probe_speed_m_per_s: f64,
}

impl Push {
    /// True if the DEM's active zone is on.
    pub fn zone_on(&self) -> bool {
        self.solver.params().active_zone
    }

    /// A fresh run of `scene`: the solver prepared (time step, contacts), the probe at rest if
    /// the scene settles first.
    pub fn new(mut scene: Scene, params: &ValidSceneParams) -> Result<Push, SceneError> {
        let p = params.get();
        let mut solver = Solver::new(params.dem());
        let mut state = std::mem::take(&mut scene.state);
        let est = solver.prepare(&mut state)?;
        let settle_done = p.settle_time_s <= 0.0;
        if !settle_done {
            // Settling under gravity with the probe at rest above the sample.
            if let Some(pr) = state.probe.as_mut() {
                pr.velocity_m_s = Default::default();
            }
        }
        let mut progress = PushProgress {
            settle_done,
            settle_steps: 0,
            push_steps: 0,
            initial_clump_m: Vec::new(),
            initial_spheres: Vec::new(),
            surface_z_m: scene.surface_z_m,
            sample_top_z_m: scene.top_z_m,
            push_start_time_s: state.time_s,
            critical_time_step_s: est.critical_s,
            time_step_limit: TimeStepLimit::of(&scene, &state, &est),
            critical_time_step_every_candidate_s: solver
                .critical_time_step_every_candidate(&state)
                .critical_s,
            settle_step_total: None,
            first_contact_depth_m: None,
            wall_time_s: 0.0,
            cpu_time_s: Some(0.0),
        };
        if settle_done {
            record_push_start(&mut progress, &state);
        }
        Ok(Push {
            scene,
            state,
            progress,
            solver,
            settle_time_s: p.settle_time_s,
            probe_speed_m_per_s: p.probe_speed_m_per_s,
        })
    }

    /// Frees what only the steps need, the contact lists and the solver's work buffers, once
    /// the push is over (no further step or checkpoint): the outputs read the poses only, and
    /// at 500 k spheres the contacts are the largest part of the state.
    pub fn release_step_memory(&mut self) {
        self.state.contacts = Default::default();
        self.state.boundary_contacts = Default::default();
        self.solver = Solver::new(&self.solver.params().clone());
        snowpen_core::memory::return_free_heap();
    }

    /// A run resumed from a checkpoint's state and counters (`scene` assembled from the same
    /// packing and parameters).
    pub fn resume(
        mut scene: Scene,
        params: &ValidSceneParams,
        state: State,
        progress: PushProgress,
    ) -> Push {
        scene.state = State::default();
        Push {
            scene,
            state,
            progress,
            solver: Solver::new(params.dem()),
            settle_time_s: params.get().settle_time_s,
            probe_speed_m_per_s: params.get().probe_speed_m_per_s,
        }
    }

    /// Tip height [m] (NaN without a probe).
    pub fn tip_z_m(&self) -> f64 {
        self.state
            .probe
            .as_ref()
            .map(|p| p.tip_position_m[2])
            .unwrap_or(f64::NAN)
    }

    /// Tip depth below the surface under the probe [m] (negative above it).
    pub fn depth_m(&self) -> f64 {
        self.progress.surface_z_m - self.tip_z_m()
    }

    /// DEM steps of the run done so far (settling and push, over all resumed parts).
    pub fn steps_done(&self) -> u64 {
        self.progress.settle_steps + self.progress.push_steps
    }

    /// Steps the whole push takes (from the start gap to the target depth).
    pub fn push_step_count(&self) -> u64 {
        let s = &self.scene;
        ((s.target_depth_m + s.start_gap_m) / (self.probe_speed_m_per_s * self.state.time_step_s))
            .ceil() as u64
    }

    /// Steps of the settling phase (0 without settling).
    pub fn settle_step_count(&self) -> u64 {
        if let Some(n) = self.progress.settle_step_total {
            n
        } else if self.settle_time_s > 0.0 {
            (self.settle_time_s / self.state.time_step_s).ceil() as u64
        } else {
            0
        }
    }

    /// Steps of the whole run: settling and push (the push's count does not depend on where
    /// settling leaves the top: it is the distance start gap + target depth over v·Δt).
    pub fn total_step_count(&self) -> u64 {
        self.settle_step_count() + self.push_step_count()
    }

    /// Calls [`PushObserver::estimate`] once the calibration of the cost is complete (or
    /// `force`d at the end of a call that was shorter); `cal` becomes None then.
    ///
    /// The first step of a call does one-off work (the first contact lists, the time-step
    /// weights): at 47 k spheres it took as long as a hundred later steps and the estimate came
    /// out 10–100× too high. So the clock restarts after it, and a call of one step gets no
    /// measured estimate.
    fn calibrate(
        &self,
        cal: &mut Option<Calibration>,
        obs: &mut dyn PushObserver,
        steps_this_call: u64,
        force: bool,
    ) -> Result<(), SceneError> {
        let Some(c) = cal.as_mut() else {
            return Ok(());
        };
        if c.from_step == 0 && steps_this_call == 1 && !force {
            c.clock = Instant::now();
            c.from_step = 1;
            return Ok(());
        }
        let steps = steps_this_call - c.from_step;
        let wall = c.clock.elapsed().as_secs_f64();
        let ready = steps >= CALIBRATION_MIN_STEPS && wall >= CALIBRATION_MIN_S;
        if (ready || force) && steps > 0 {
            let measured = c.before.measured(steps, wall);
            *cal = None;
            obs.estimate(self, &measured)?;
        }
        Ok(())
    }

    /// Runs what is left of both phases under `obs`. Returns true when the target depth was
    /// reached, false when an observer stopped the run ([`Pause::Stop`], after its checkpoint).
    pub fn run(&mut self, obs: &mut dyn PushObserver) -> Result<bool, SceneError> {
        let started = Instant::now();
        let wall_before = self.progress.wall_time_s;
        let cpu_before = self.progress.cpu_time_s;
        let cpu_start = snowpen_core::cpu::pool_cpu_time_s();
        let cpu_so_far = move || {
            let now = snowpen_core::cpu::pool_cpu_time_s()?;
            Some(cpu_before? + now - cpu_start?)
        };
        let mut steps_this_call = 0u64;
        let mut completed = true;
        // The cost estimate: counts now, the measured cost after the first steps.
        let total_steps = self.total_step_count();
        let before = CostEstimate::before(
            total_steps,
            total_steps.saturating_sub(self.steps_done()),
            self.state.spheres.len(),
        );
        obs.estimate(self, &before)?;
        let mut cal = Some(Calibration {
            before,
            clock: Instant::now(),
            from_step: 0,
        });
        // Checkpoints (if asked for) before the step; true = stop now.
        let pause = |push: &mut Push, obs: &mut dyn PushObserver, steps: u64| {
            let p = obs.pause(steps);
            if p == Pause::No {
                return Ok(false);
            }
            push.progress.wall_time_s = wall_before + started.elapsed().as_secs_f64();
            push.progress.cpu_time_s = cpu_so_far();
            obs.checkpoint(push)?;
            Ok::<bool, SceneError>(p == Pause::Stop)
        };

        if !self.progress.settle_done {
            let mut n = self.settle_step_count();
            self.progress.settle_step_total = Some(n);
            obs.begin("settling", n, self.progress.settle_steps.min(n));
            while self.progress.settle_steps < n {
                if pause(self, obs, steps_this_call)? {
                    completed = false;
                    break;
                }
                snowpen_core::hold::point("dem-step", self.steps_done());
                let dt = self.state.time_step_s;
                self.solver.step(&mut self.state)?;
                steps_this_call += 1;
                self.progress.settle_steps += 1;
                if self.state.time_step_s != dt {
                    // The solver lowered the step: the settling time left at the new step
                    // (until the push starts, push_start_time_s is the start of settling).
                    let left =
                        self.settle_time_s - (self.state.time_s - self.progress.push_start_time_s);
                    n = self.progress.settle_steps
                        + (left.max(0.0) / self.state.time_step_s).ceil() as u64;
                    self.progress.settle_step_total = Some(n);
                }
                obs.stepped(self.progress.settle_steps);
                self.calibrate(&mut cal, obs, steps_this_call, false)?;
            }
            if completed {
                self.place_probe_on_settled_top();
            }
        }
        if completed {
            obs.push_started(self)?;
            self.scene.top_z_m = self.progress.sample_top_z_m;
            self.scene.surface_z_m = self.progress.surface_z_m;
            let total = self.push_step_count();
            obs.begin("penetration", total, self.progress.push_steps.min(total));
            loop {
                let depth = self.depth_m();
                obs.at_depth(self, depth)?;
                if depth >= self.scene.target_depth_m {
                    break;
                }
                if pause(self, obs, steps_this_call)? {
                    completed = false;
                    break;
                }
                snowpen_core::hold::point("dem-step", self.steps_done());
                let t = self.state.time_s;
                self.solver.step(&mut self.state)?;
                steps_this_call += 1;
                self.progress.push_steps += 1;
                let f = self
                    .state
                    .probe
                    .as_ref()
                    .map(|pr| pr.force_n)
                    .unwrap_or([0.0; 3]);
                if self.progress.first_contact_depth_m.is_none() && f.iter().any(|&x| x != 0.0) {
                    self.progress.first_contact_depth_m = Some(depth);
                }
                let record = ForceRecord {
                    time_s: t,
                    depth_m: depth,
                    force_n: [f[0] as f32, f[1] as f32, f[2] as f32],
                    broken_bonds: self.state.bond_breaks.len() as u32,
                };
                obs.pushed(self, &record)?;
                obs.stepped(self.progress.push_steps);
                self.calibrate(&mut cal, obs, steps_this_call, false)?;
            }
        }
        self.calibrate(&mut cal, obs, steps_this_call, true)?;
        self.progress.wall_time_s = wall_before + started.elapsed().as_secs_f64();
        self.progress.cpu_time_s = cpu_so_far();
        Ok(completed)
    }

    /// End of settling: the probe goes `start_gap_m` above the surface under it on the settled
    /// sample, moving down.
    fn place_probe_on_settled_top(&mut self) {
        let spheres = spheres_of(&self.state);
        self.progress.sample_top_z_m = spheres
            .iter()
            .map(|(c, r)| c[2] + r)
            .fold(f64::NEG_INFINITY, f64::max);
        if let Some(pr) = self.state.probe.as_mut() {
            // Settling cannot empty the footprint of a probe that was over the sample: fall
            // back to the sample top only if it did (spheres that left through the sides).
            self.progress.surface_z_m =
                surface_under_probe_z_m(pr, &spheres, self.state.periodic.as_ref())
                    .unwrap_or(self.progress.sample_top_z_m);
            pr.velocity_m_s = [0.0, 0.0, -self.probe_speed_m_per_s].into();
            pr.tip_position_m[2] = self.progress.surface_z_m + self.scene.start_gap_m;
        }
        self.state.verlet.dirty = true;
        self.progress.settle_done = true;
        record_push_start(&mut self.progress, &self.state);
    }
}

/// Records the start-of-push reference (positions, time) used by the outputs.
fn record_push_start(progress: &mut PushProgress, state: &State) {
    progress.initial_clump_m = clump_positions(state);
    progress.initial_spheres = spheres_of(state);
    progress.push_start_time_s = state.time_s;
}
