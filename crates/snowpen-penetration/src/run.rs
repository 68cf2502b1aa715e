//! A penetration run with files: the [`Push`] under the file observers (force log, VTU
//! snapshots, checkpoints, progress), then the post-processed outputs (binned curve, broken
//! bonds, displacements, plots, ParaView series, summary).

use crate::assemble::{assemble, Scene};
use crate::checkpoint::{load_checkpoint, run_key, Checkpointer};
use crate::cost::{human_duration, CostEstimate};
use crate::forcelog::{read_force_log, ForceLogWriter, ForceRecord};
use crate::push::{
    clump_positions, spheres_of, Pause, Push, PushObserver, TimeStepChangeReport, TimeStepLimit,
};
use crate::{io, SceneError, ValidSceneParams};
use serde::{Deserialize, Serialize};
use snowpen_core::{Packing, Progress};
use snowpen_dem::{BreakMode, State, FLAG_ACTIVE, FLAG_BONDED, V3};
use snowpen_smp::signal::{bin_to_spacing, force_stats, ForceStats};
use snowpen_viz::vtk::{
    probe_surface, write_pvd, write_snapshot, PvdEntry, SnapshotBond, SnapshotSphere,
};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File names written by [`run_penetration`] in its output directory.
pub mod files {
    /// Per-step force log (binary, see [`crate::forcelog`]).
    pub const FORCE_LOG: &str = "probe_force.bin";
    /// Force binned to the SMP spacing: `distance_mm,force_N` (depth below the surface under the
    /// probe, F_z).
    pub const FORCE_BINNED: &str = "probe_force_binned.csv";
    /// Broken-bond log.
    pub const BROKEN_BONDS: &str = "broken_bonds.csv";
    /// Grain displacement table.
    pub const DISPLACEMENT: &str = "grain_displacement.csv";
    /// Summary (JSON).
    pub const SUMMARY: &str = "penetration_summary.json";
    /// ParaView time series.
    pub const PVD: &str = "penetration.pvd";
    /// Checkpoint directory.
    pub const CHECKPOINT_DIR: &str = "checkpoint";
}

/// What a penetration run did and measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PenetrationSummary {
    /// False if the run stopped early (`stop_after_steps`); a rerun resumes from the checkpoint.
    pub completed: bool,
    /// True if this call resumed from a checkpoint.
    pub resumed: bool,
    /// Steps of the settling phase.
    pub settle_steps: u64,
    /// Steps of the push.
    pub push_steps: u64,
    /// Time step at the end [s] (the start's, unless the solver lowered it: `time_step_changes`).
    pub time_step_s: f64,
    /// Critical time step estimate at the start [s].
    pub critical_time_step_s: f64,
    /// The clump that sets the critical step at the start.
    pub time_step_limit: Option<TimeStepLimit>,
    /// The earlier, conservative estimate at the start (every Verlet candidate and a virtual
    /// probe contact on every sphere counted) [s], for comparison.
    #[serde(default)]
    pub critical_time_step_every_candidate_s: f64,
    /// Every lowering of the step during the run, with the clump that forced it.
    #[serde(default)]
    pub time_step_changes: Vec<TimeStepChangeReport>,
    /// Verlet list builds so far: sphere pairs, boundary (probe and walls).
    #[serde(default)]
    pub list_builds: [u64; 2],
    /// Of those, builds made early by a time-step check (far candidates shed).
    #[serde(default)]
    pub early_list_builds: u64,
    /// Time-step checks between builds (a list's motion passed a stiffness level).
    #[serde(default)]
    pub time_step_checks: u64,
    /// Simulated time at the end [s].
    pub simulated_time_s: f64,
    /// Wall-clock time of the DEM steps (over all resumed parts) [s].
    pub wall_time_s: f64,
    /// CPU time of the DEM steps over all resumed parts, summed over the pool's threads [s]
    /// (None: unknown). Load-dependent, so kept out of the reports: a caller reads it here.
    #[serde(skip)]
    pub steps_cpu_time_s: Option<f64>,
    /// Of those, the CPU time of the parts before this call (0 when it did not resume; None:
    /// the checkpoint it resumed from did not record it) [s]. Kept out of the reports.
    #[serde(skip)]
    pub earlier_parts_cpu_time_s: Option<f64>,
    /// Spheres in the scene.
    pub spheres: usize,
    /// Clumps (grains × copies).
    pub clumps: usize,
    /// Bonded sphere pairs at the start.
    pub bonds: usize,
    /// Sphere-pair bonds broken.
    pub broken_bonds: usize,
    /// Probe base radius [m].
    pub probe_radius_m: f64,
    /// Height of the snow surface under the probe, depth 0 of the curve [m] (frame of the
    /// packing).
    pub surface_z_m: f64,
    /// Height of the sample top (the highest sphere top anywhere) [m].
    pub sample_top_z_m: f64,
    /// Target depth below the surface under the probe [m].
    pub target_depth_m: f64,
    /// Tip depth reached [m].
    pub reached_depth_m: f64,
    /// Tip depth of the first non-zero probe force [m] (None: never touched).
    pub first_contact_depth_m: Option<f64>,
    /// Statistics of the binned F_z over depths ≥ 0 [N].
    pub force: Option<ForceStats>,
    /// Mean magnitude of the lateral probe force over the push steps below the surface [N].
    pub mean_lateral_force_n: f64,
    /// Radius [probe radii] beyond which the mean grain displacement stays below 5 % of its
    /// maximum (None if undetermined).
    pub displacement_decay_radius_probe_radii: Option<f64>,
    /// The cost estimate of this call, measured over its first steps ([`crate::cost`]);
    /// machine- and load-dependent like `wall_time_s`.
    pub cost_estimate: Option<CostEstimate>,
    /// What the active zone did (None when it is off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub active_zone: Option<ZoneReport>,
    /// What mass scaling did (None when it is off or scaled nothing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_scaling: Option<MassScalingReport>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// The active zone's work over the run (settling and push).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZoneReport {
    /// Times a clump fell asleep.
    pub sleep_events: u64,
    /// Times a clump was woken.
    pub wake_events: u64,
    /// Clumps asleep at the end.
    pub asleep_at_end: usize,
    /// Member spheres moved by the integration, summed over the steps.
    pub sphere_updates: u64,
    /// `sphere_updates` over spheres × steps (1 for the full model).
    pub sphere_update_fraction: f64,
}

/// The clumps mass scaling made heavier (`mass_scaling_time_step_s` or `mass_scaling_step_factor`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MassScalingReport {
    /// Clumps scaled.
    pub clumps: usize,
    /// Of the dynamic clumps' true mass, the fraction scaled clumps hold.
    pub scaled_mass_fraction: f64,
    /// Inertial mass added, as a fraction of the dynamic clumps' true mass.
    pub added_mass_fraction: f64,
    /// Largest factor.
    pub max_factor: f64,
}

impl MassScalingReport {
    fn of(state: &snowpen_dem::State) -> Option<Self> {
        let cl = &state.clumps;
        let (mut n, mut total, mut scaled, mut added, mut max) = (0, 0.0, 0.0, 0.0, 1.0f64);
        for (c, &s) in cl.mass_scale.iter().enumerate() {
            if cl.kinematic[c] {
                continue;
            }
            let true_mass = cl.mass_kg[c] / s;
            total += true_mass;
            if s > 1.0 {
                n += 1;
                scaled += true_mass;
                added += cl.mass_kg[c] - true_mass;
                max = max.max(s);
            }
        }
        (n > 0).then(|| MassScalingReport {
            clumps: n,
            scaled_mass_fraction: scaled / total,
            added_mass_fraction: added / total,
            max_factor: max,
        })
    }
}

/// With a periodic cell, shifts each (initial, final) position pair by the whole periods that
/// bring the initial position nearest the probe axis, so radial distances from the axis are
/// minimum-image distances. Displacements (final − initial) are unchanged: the DEM never wraps
/// positions. Without a cell the positions are returned as they are.
pub(crate) fn near_axis(
    scene: &Scene,
    initial_m: &[[f64; 3]],
    final_m: &[[f64; 3]],
) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let Some(cell) = scene.periodic else {
        return (initial_m.to_vec(), final_m.to_vec());
    };
    let axis = V3::new(scene.axis_xy_m[0], scene.axis_xy_m[1], 0.0);
    initial_m
        .iter()
        .zip(final_m)
        .map(|(a, b)| {
            let a0 = V3::new(a[0], a[1], 0.0);
            let shift = cell.image_near(&a0, &axis) - a0;
            (
                [a[0] + shift.x, a[1] + shift.y, a[2]],
                [b[0] + shift.x, b[1] + shift.y, b[2]],
            )
        })
        .unzip()
}

/// The summary as far as the run went (settling and push counters, sizes, depths); the
/// post-processed fields (force statistics, displacement decay, files) are left empty.
fn summary_so_far(
    completed: bool,
    resumed: bool,
    push: &Push,
    reached_depth_m: f64,
) -> PenetrationSummary {
    let (prog, state, scene) = (&push.progress, &push.state, &push.scene);
    PenetrationSummary {
        completed,
        resumed,
        settle_steps: prog.settle_steps,
        push_steps: prog.push_steps,
        time_step_s: state.time_step_s,
        critical_time_step_s: prog.critical_time_step_s,
        time_step_limit: prog.time_step_limit.clone(),
        critical_time_step_every_candidate_s: prog.critical_time_step_every_candidate_s,
        time_step_changes: TimeStepChangeReport::all(scene, state),
        list_builds: [state.verlet.pair_builds, state.verlet.boundary_builds],
        early_list_builds: state.verlet.early_builds,
        time_step_checks: state.verlet.time_step_checks,
        simulated_time_s: state.time_s,
        wall_time_s: prog.wall_time_s,
        steps_cpu_time_s: prog.cpu_time_s,
        earlier_parts_cpu_time_s: None,
        spheres: state.spheres.len(),
        clumps: state.clumps.len(),
        bonds: scene.bond_pairs.len(),
        broken_bonds: state.bond_breaks.len(),
        probe_radius_m: scene.probe_radius_m,
        surface_z_m: prog.surface_z_m,
        sample_top_z_m: prog.sample_top_z_m,
        target_depth_m: scene.target_depth_m,
        reached_depth_m,
        first_contact_depth_m: prog.first_contact_depth_m,
        force: None,
        mean_lateral_force_n: 0.0,
        displacement_decay_radius_probe_radii: None,
        cost_estimate: None,
        active_zone: push.zone_on().then(|| {
            let z = &state.sleep;
            let steps = prog.settle_steps + prog.push_steps;
            ZoneReport {
                sleep_events: z.sleep_events,
                wake_events: z.wake_events,
                asleep_at_end: z.asleep_count,
                sphere_updates: z.sphere_updates,
                sphere_update_fraction: z.sphere_updates as f64
                    / (state.spheres.len() as f64 * steps.max(1) as f64),
            }
        }),
        mass_scaling: MassScalingReport::of(state),
        files: Vec::new(),
    }
}

fn write_snapshot_files(
    dir: &Path,
    index: u32,
    scene: &Scene,
    state: &State,
    pvd: &mut Vec<(f64, u32, String)>,
) -> Result<(), SceneError> {
    let s = &state.spheres;
    let spheres: Vec<SnapshotSphere> = (0..s.len())
        .map(|i| SnapshotSphere {
            center_m: [s.position_m[i][0], s.position_m[i][1], s.position_m[i][2]],
            radius_m: s.radius_m[i],
            clump_id: scene.clump_ids[s.clump[i] as usize],
            velocity_m_per_s: [
                s.velocity_m_s[i][0],
                s.velocity_m_s[i][1],
                s.velocity_m_s[i][2],
            ],
        })
        .collect();
    let bonds: Vec<SnapshotBond> = scene
        .bond_pairs
        .iter()
        .map(|&(a, b)| {
            let c = state.contacts.find(a, b);
            let (intact, force) = match c {
                Some(k) => {
                    let st = state.contacts.state[k];
                    let f = state.contacts.output[k].force_n;
                    let active = st.flags & FLAG_ACTIVE != 0;
                    (
                        st.flags & FLAG_BONDED != 0,
                        if active {
                            (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()
                        } else {
                            0.0
                        },
                    )
                }
                None => (false, 0.0),
            };
            SnapshotBond {
                sphere_a: a,
                sphere_b: b,
                force_n: force,
                broken: !intact,
            }
        })
        .collect();
    let probe = state.probe.as_ref().map(|p| {
        let t = p.tip_position_m;
        probe_surface(
            [t[0], t[1], t[2]],
            p.base_radius_m,
            0.5 * p.apex_angle_rad,
            p.cone_height_m() + p.shaft_length_m,
            32,
        )
    });
    let (_, entries) = write_snapshot(
        dir,
        "penetration",
        index as usize,
        state.time_s,
        &spheres,
        &bonds,
        probe.as_ref(),
    )?;
    for e in entries {
        pvd.push((e.time_s, e.part, e.file));
    }
    Ok(())
}

/// The observers of a run with files: the force log, the VTU snapshots at evenly spaced depths,
/// the checkpoints and the progress bars.
struct FileOutputs<'a> {
    out_dir: &'a Path,
    log_path: PathBuf,
    /// Records of the log to keep on resuming a push (None: start a new log).
    resume_log_records: Option<u64>,
    log: Option<ForceLogWriter>,
    snapshot_count: u32,
    next_snapshot: u32,
    pvd: Vec<(f64, u32, String)>,
    checkpointer: Checkpointer,
    progress: &'a dyn Progress,
    /// `[dem] max_estimated_wall_time_h`.
    max_estimated_wall_time_h: f64,
    /// The latest cost estimate of this call.
    estimate: Option<CostEstimate>,
}

impl FileOutputs<'_> {
    /// Tip depth [m] of snapshot `k`: the first at the start, the last at the target depth.
    fn snapshot_depth(&self, scene: &Scene, k: u32) -> f64 {
        let (target, gap, n) = (scene.target_depth_m, scene.start_gap_m, self.snapshot_count);
        if n <= 1 {
            target
        } else if k == 0 {
            f64::NEG_INFINITY
        } else {
            -gap + (target + gap) * k as f64 / (n - 1) as f64
        }
    }
}

impl PushObserver for FileOutputs<'_> {
    fn begin(&mut self, phase: &str, total: u64, done: u64) {
        self.progress.begin(phase, total);
        self.progress.advance(done);
    }
    fn stepped(&mut self, steps: u64) {
        if steps.is_multiple_of(1000) {
            self.progress.advance(1000);
        }
    }
    fn pause(&mut self, steps_this_call: u64) -> Pause {
        self.checkpointer.due(steps_this_call)
    }
    fn estimate(&mut self, _push: &Push, estimate: &CostEstimate) -> Result<(), SceneError> {
        self.progress.note(&estimate.describe());
        self.estimate = Some(estimate.clone());
        let limit_s = self.max_estimated_wall_time_h * 3600.0;
        match estimate.estimated_wall_time_s {
            Some(w) if w > limit_s => Err(SceneError::CostLimit(format!(
                "refused: the estimated wall time {} exceeds the limit of {} h ({}); raise it with `max_estimated_wall_time_h` in [dem] (e.g. --set dem.max_estimated_wall_time_h={}), or make the scene cheaper (fewer spheres, a shorter push, a larger time step)",
                human_duration(w),
                self.max_estimated_wall_time_h,
                estimate.describe(),
                (w / 3600.0 * 2.0).ceil().max(1.0)
            ))),
            _ => Ok(()),
        }
    }
    fn checkpoint(&mut self, push: &Push) -> Result<(), SceneError> {
        let records = match self.log.as_mut() {
            Some(log) => {
                log.flush()?;
                log.records
            }
            None => 0,
        };
        self.checkpointer
            .save(push, records, self.next_snapshot, &self.pvd)
    }
    fn push_started(&mut self, _push: &Push) -> Result<(), SceneError> {
        self.log = Some(match self.resume_log_records {
            Some(n) => ForceLogWriter::resume(&self.log_path, n)?,
            None => ForceLogWriter::create(&self.log_path)?,
        });
        Ok(())
    }
    fn at_depth(&mut self, push: &Push, depth_m: f64) -> Result<(), SceneError> {
        if push.progress.push_steps.is_multiple_of(1000) {
            self.progress.status(&format!(
                "depth {:.3} of {:.3} mm",
                depth_m * 1e3,
                push.scene.target_depth_m * 1e3
            ));
        }
        while self.next_snapshot < self.snapshot_count
            && depth_m >= self.snapshot_depth(&push.scene, self.next_snapshot)
        {
            write_snapshot_files(
                self.out_dir,
                self.next_snapshot,
                &push.scene,
                &push.state,
                &mut self.pvd,
            )?;
            self.next_snapshot += 1;
        }
        Ok(())
    }
    fn pushed(&mut self, _push: &Push, record: &ForceRecord) -> Result<(), SceneError> {
        match self.log.as_mut() {
            Some(log) => log.push(*record),
            None => Err(SceneError::ForceLog(
                "a force record came before the push started".into(),
            )),
        }
    }
}

/// Runs the penetration of `packing` with `params`, writing every output into `out_dir`.
///
/// If `out_dir/checkpoint` holds a checkpoint of the same packing and physical parameters, the
/// run resumes from it (bit for bit: the DEM state round-trips exactly; the force log is cut
/// back to the checkpoint), in the settling phase or in the push.
///
/// The time-step loop runs on a worker of the current rayon pool (the calling thread's own if it
/// is one): every step makes several parallel calls, and from a thread outside the pool each call
/// would be handed to the pool and waited for (a wake-up and a sleep per call, ≈ 10 µs: on small
/// scenes more than the step itself). Same results either way.
pub fn run_penetration(
    packing: &Packing,
    params: &ValidSceneParams,
    out_dir: &Path,
    progress: &dyn Progress,
) -> Result<PenetrationSummary, SceneError> {
    if rayon::current_thread_index().is_some() {
        run_penetration_on_worker(packing, params, out_dir, progress)
    } else {
        rayon::scope(|_| run_penetration_on_worker(packing, params, out_dir, progress))
    }
}

/// [`run_penetration`], called on a rayon worker thread.
fn run_penetration_on_worker(
    packing: &Packing,
    params: &ValidSceneParams,
    out_dir: &Path,
    progress: &dyn Progress,
) -> Result<PenetrationSummary, SceneError> {
    let p = params.get();
    std::fs::create_dir_all(out_dir).map_err(|e| io(out_dir, e))?;
    let ck_dir = out_dir.join(files::CHECKPOINT_DIR);
    let key = run_key(packing, params)?;
    let scene = assemble(packing, params)?;
    // The packing's reading and the assembly leave scratch behind: back to the OS before the
    // solver builds its contact lists (the peak of the run is there).
    snowpen_core::memory::return_free_heap();
    let log_path = out_dir.join(files::FORCE_LOG);
    let (mut push, resumed_from) = match load_checkpoint(&ck_dir, &key) {
        Some((state, ck)) => (
            Push::resume(scene, params, state, ck.push.clone()),
            Some(ck),
        ),
        None => {
            let push = Push::new(scene, params)?;
            let _ = std::fs::remove_dir_all(&ck_dir);
            (push, None)
        }
    };
    // Likewise the first contact search's scratch, before the steps.
    snowpen_core::memory::return_free_heap();
    let resumed = resumed_from.is_some();
    let earlier_parts_cpu_time_s = push.progress.cpu_time_s;
    let mut outputs = FileOutputs {
        out_dir,
        log_path: log_path.clone(),
        // A checkpoint taken during the push already has its force log.
        resume_log_records: resumed_from
            .as_ref()
            .filter(|ck| ck.push.settle_done)
            .map(|ck| ck.records),
        log: None,
        snapshot_count: p.snapshot_count,
        next_snapshot: resumed_from.as_ref().map_or(0, |ck| ck.next_snapshot),
        pvd: resumed_from.map(|ck| ck.pvd).unwrap_or_default(),
        checkpointer: Checkpointer {
            dir: ck_dir.clone(),
            key,
            interval_s: p.run.checkpoint_interval_s,
            interval_steps: p.run.checkpoint_interval_steps,
            stop_after_steps: p.run.stop_after_steps,
            last: Instant::now(),
        },
        progress,
        max_estimated_wall_time_h: p.run.max_estimated_wall_time_h,
        estimate: None,
    };
    let completed = push.run(&mut outputs)?;
    if !push.progress.settle_done {
        // Stopped while settling: nothing is written but the checkpoint.
        let mut summary = summary_so_far(false, resumed, &push, 0.0);
        summary.earlier_parts_cpu_time_s = earlier_parts_cpu_time_s;
        summary.cost_estimate = outputs.estimate.take();
        return Ok(summary);
    }
    if let Some(mut log) = outputs.log.take() {
        log.flush()?;
    }
    let mut written = vec![log_path.clone()];

    // The summary as far as the push goes; the post-processed fields are filled in below.
    let mut summary = summary_so_far(completed, resumed, &push, push.depth_m());
    summary.earlier_parts_cpu_time_s = earlier_parts_cpu_time_s;
    summary.cost_estimate = outputs.estimate.take();
    if !completed {
        summary.files = written;
        return Ok(summary);
    }
    push.release_step_memory();
    let (state, scene, prog) = (&push.state, &push.scene, &push.progress);
    let (gap, target) = (scene.start_gap_m, scene.target_depth_m);

    // --- outputs -------------------------------------------------------------------------
    let records = read_force_log(&log_path)?;
    let depth_mm: Vec<f64> = records.iter().map(|r| r.depth_m * 1e3).collect();
    let fz: Vec<f64> = records.iter().map(|r| r.force_n[2] as f64).collect();
    let binned = bin_to_spacing(&depth_mm, &fz, p.smp_spacing_mm)?;
    let binned_path = out_dir.join(files::FORCE_BINNED);
    snowpen_smp::profile::write_samples_csv(&binned_path, &binned.distance_mm, &binned.force_n)?;
    written.push(binned_path);
    let below: Vec<&ForceRecord> = records.iter().filter(|r| r.depth_m >= 0.0).collect();
    let mean_lateral = if below.is_empty() {
        0.0
    } else {
        below
            .iter()
            .map(|r| (r.force_n[0] as f64).hypot(r.force_n[1] as f64))
            .sum::<f64>()
            / below.len() as f64
    };

    // Broken bonds.
    let v = p.probe_speed_m_per_s;
    let break_depth_mm: Vec<f64> = state
        .bond_breaks
        .iter()
        .map(|b| ((b.time_s - prog.push_start_time_s) * v - gap) * 1e3)
        .collect();
    let bb_path = out_dir.join(files::BROKEN_BONDS);
    {
        let f = std::fs::File::create(&bb_path).map_err(|e| io(&bb_path, e))?;
        let mut w = std::io::BufWriter::new(f);
        let e = |x| io(&bb_path, x);
        writeln!(w, "time_s,step,sphere_a,sphere_b,clump_a,clump_b,mode,normal_force_n,shear_force_n,depth_mm").map_err(e)?;
        for (b, d) in state.bond_breaks.iter().zip(&break_depth_mm) {
            let ca = scene.clump_ids[state.spheres.clump[b.sphere_a as usize] as usize];
            let cb = scene.clump_ids[state.spheres.clump[b.sphere_b as usize] as usize];
            let mode = match b.mode {
                BreakMode::Tension => "tension",
                BreakMode::Shear => "shear",
            };
            writeln!(
                w,
                "{},{},{},{},{ca},{cb},{mode},{},{},{d}",
                b.time_s, b.step, b.sphere_a, b.sphere_b, b.normal_force_n, b.shear_force_n
            )
            .map_err(e)?;
        }
        w.flush().map_err(e)?;
    }
    written.push(bb_path);

    // Grain displacements.
    let final_clump = clump_positions(state);
    let (initial_near, final_near) = near_axis(scene, &prog.initial_clump_m, &final_clump);
    let disp = crate::analysis::radial_displacements(&initial_near, &final_near, scene.axis_xy_m);
    let disp_path = out_dir.join(files::DISPLACEMENT);
    {
        let f = std::fs::File::create(&disp_path).map_err(|e| io(&disp_path, e))?;
        let mut w = std::io::BufWriter::new(f);
        let e = |x| io(&disp_path, x);
        writeln!(
            w,
            "clump_id,copy,r_m,z_m,radial_displacement_m,vertical_displacement_m"
        )
        .map_err(e)?;
        for (k, d) in disp.iter().enumerate() {
            writeln!(
                w,
                "{},{},{},{},{},{}",
                scene.clump_ids[k], scene.clump_copy[k], d.r_m, d.z_m, d.radial_m, d.vertical_m
            )
            .map_err(e)?;
        }
        w.flush().map_err(e)?;
    }
    written.push(disp_path);
    let binned_disp = crate::analysis::bin_by_radius(&disp, 0.5 * scene.probe_radius_m);
    let decay = crate::analysis::decay_radius(&binned_disp, scene.probe_radius_m, 0.05);

    // Plots.
    written.extend(crate::analysis::plot_force_depth(
        &binned.distance_mm,
        &binned.force_n,
        p.moving_average_samples,
        "simulated penetration: force on the probe",
        &out_dir.join("penetration_force"),
    )?);
    written.extend(crate::analysis::plot_broken_bonds(
        &break_depth_mm,
        target * 1e3,
        &out_dir.join("penetration_broken_bonds"),
    )?);
    written.extend(crate::analysis::plot_displacement(
        &disp,
        scene.probe_radius_m,
        &out_dir.join("penetration_displacement"),
    )?);
    let final_spheres = spheres_of(state);
    let centres = |v: &[([f64; 3], f64)]| v.iter().map(|(c, _)| *c).collect::<Vec<_>>();
    let (c0, c1) = near_axis(
        scene,
        &centres(&prog.initial_spheres),
        &centres(&final_spheres),
    );
    let with_radius = |c: Vec<[f64; 3]>, v: &[([f64; 3], f64)]| -> Vec<([f64; 3], f64)> {
        c.into_iter().zip(v).map(|(c, (_, r))| (c, *r)).collect()
    };
    written.extend(crate::analysis::plot_slice(
        &with_radius(c0, &prog.initial_spheres),
        &with_radius(c1, &final_spheres),
        scene.axis_xy_m[1],
        &out_dir.join("penetration_slice"),
    )?);

    // ParaView series.
    let pvd_path = out_dir.join(files::PVD);
    let entries: Vec<PvdEntry> = outputs
        .pvd
        .iter()
        .map(|(t, part, f)| PvdEntry {
            time_s: *t,
            part: *part,
            file: f.clone(),
        })
        .collect();
    write_pvd(&pvd_path, &entries)?;
    written.push(pvd_path);
    written.extend(entries.iter().map(|e| out_dir.join(&e.file)));

    summary.force = force_stats(&binned.force_n);
    summary.mean_lateral_force_n = mean_lateral;
    summary.displacement_decay_radius_probe_radii = decay;
    summary.files = written;
    let sum_path = out_dir.join(files::SUMMARY);
    let text =
        serde_json::to_string_pretty(&summary).map_err(|e| SceneError::Resume(e.to_string()))?;
    std::fs::write(&sum_path, text).map_err(|e| io(&sum_path, e))?;
    let _ = std::fs::remove_dir_all(&ck_dir);
    Ok(summary)
}
