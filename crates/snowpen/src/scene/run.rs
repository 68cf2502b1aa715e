//! Running the penetration: optional settling, the constant-speed push, streaming outputs,
//! snapshots, checkpoints and the final post-processing.

use super::assemble::{assemble, Scene};
use super::forcelog::{read_force_log, ForceLogWriter, ForceRecord};
use super::{SceneError, ValidSceneParams, SCENE_VERSION};
use serde::{Deserialize, Serialize};
use snowpen_core::{Packing, Progress};
use snowpen_dem::{BreakMode, Solver, State, FLAG_ACTIVE, FLAG_BONDED, V3};
use snowpen_post::signal::{bin_to_spacing, force_stats, ForceStats};
use snowpen_post::vtk::{
    probe_surface, write_pvd, write_snapshot, PvdEntry, SnapshotBond, SnapshotSphere,
};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File names written by [`run_penetration`] in its output directory.
pub mod files {
    /// Per-step force log (binary, see [`super::super::forcelog`]).
    pub const FORCE_LOG: &str = "probe_force.bin";
    /// Force binned to the SMP spacing: `distance_mm,force_N` (depth below the sample top, F_z).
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
    /// Time step [s].
    pub time_step_s: f64,
    /// Critical time step estimate at the start [s].
    pub critical_time_step_s: f64,
    /// Simulated time at the end [s].
    pub simulated_time_s: f64,
    /// Wall-clock time of the DEM steps (over all resumed parts) [s].
    pub wall_time_s: f64,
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
    /// Target depth below the sample top [m].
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
    /// Files written.
    pub files: Vec<PathBuf>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointProgress {
    scene_version: u32,
    key: String,
    /// File (in the checkpoint directory) holding the DEM state this progress belongs to.
    #[serde(default)]
    state_file: String,
    /// False while settling (checkpoints taken then resume the settling); absent in
    /// checkpoints written before settling was resumable, which were all taken during the push.
    #[serde(default = "settle_done_default")]
    settle_done: bool,
    settle_steps: u64,
    push_steps: u64,
    records: u64,
    next_snapshot: u32,
    pvd: Vec<(f64, u32, String)>,
    initial_clump_m: Vec<[f64; 3]>,
    initial_spheres: Vec<([f64; 3], f64)>,
    top_z_m: f64,
    push_start_time_s: f64,
    critical_time_step_s: f64,
    first_contact_depth_m: Option<f64>,
    wall_time_s: f64,
}

fn settle_done_default() -> bool {
    true
}

/// Records the start-of-push reference (positions, top, time) used by the outputs.
fn record_push_start(prog: &mut CheckpointProgress, state: &State) {
    prog.initial_clump_m = state
        .clumps
        .position_m
        .iter()
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    prog.initial_spheres = spheres_of(state);
    prog.push_start_time_s = state.time_s;
}

fn io(path: &Path, e: std::io::Error) -> SceneError {
    SceneError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

fn run_key(packing: &Packing, params: &ValidSceneParams) -> Result<String, SceneError> {
    let mut p = params.get().clone();
    // Run-control fields do not change the physics.
    p.stop_after_steps = None;
    p.checkpoint_interval_s = 0.0;
    let text = serde_json::to_string(&(SCENE_VERSION, &p, packing))
        .map_err(|e| SceneError::Resume(e.to_string()))?;
    Ok(blake3::hash(text.as_bytes()).to_hex().to_string())
}

fn spheres_of(state: &State) -> Vec<([f64; 3], f64)> {
    let s = &state.spheres;
    s.position_m
        .iter()
        .zip(&s.radius_m)
        .map(|(p, r)| ([p[0], p[1], p[2]], *r))
        .collect()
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
    prog: &CheckpointProgress,
    state: &State,
    scene: &Scene,
    reached_depth_m: f64,
) -> PenetrationSummary {
    PenetrationSummary {
        completed,
        resumed,
        settle_steps: prog.settle_steps,
        push_steps: prog.push_steps,
        time_step_s: state.time_step_s,
        critical_time_step_s: prog.critical_time_step_s,
        simulated_time_s: state.time_s,
        wall_time_s: prog.wall_time_s,
        spheres: state.spheres.len(),
        clumps: state.clumps.len(),
        bonds: scene.bond_pairs.len(),
        broken_bonds: state.bond_breaks.len(),
        probe_radius_m: scene.probe_radius_m,
        target_depth_m: scene.target_depth_m,
        reached_depth_m,
        first_contact_depth_m: prog.first_contact_depth_m,
        force: None,
        mean_lateral_force_n: 0.0,
        displacement_decay_radius_probe_radii: None,
        files: Vec::new(),
    }
}

fn tip_z(state: &State) -> f64 {
    state
        .probe
        .as_ref()
        .map(|p| p.tip_position_m[2])
        .unwrap_or(f64::NAN)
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

/// Writes a checkpoint so that a kill at any moment leaves a consistent (state, progress) pair:
/// the state goes to a step-numbered file first, then `progress.json` (which names that file) is
/// replaced atomically, and only then are older state files removed.
fn save_checkpoint(dir: &Path, state: &State, prog: &CheckpointProgress) -> Result<(), SceneError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let state_file = format!("state-{:012}.json", state.step_count);
    state.save_checkpoint(&dir.join(&state_file))?;
    let mut prog = prog.clone();
    prog.state_file = state_file.clone();
    let tmp = dir.join("progress.json.tmp");
    let text = serde_json::to_string(&prog).map_err(|e| SceneError::Resume(e.to_string()))?;
    std::fs::write(&tmp, text).map_err(|e| io(&tmp, e))?;
    let dst = dir.join("progress.json");
    std::fs::rename(&tmp, &dst).map_err(|e| io(&dst, e))?;
    // Older states are no longer referenced; removing them is best-effort.
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("state") && name.ends_with(".json") && name != state_file {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

fn load_checkpoint(dir: &Path, key: &str) -> Option<(State, CheckpointProgress)> {
    let text = std::fs::read_to_string(dir.join("progress.json")).ok()?;
    let prog: CheckpointProgress = serde_json::from_str(&text).ok()?;
    if prog.key != key || prog.scene_version != SCENE_VERSION || prog.state_file.is_empty() {
        return None;
    }
    let state = State::load_checkpoint(&dir.join(&prog.state_file)).ok()?;
    Some((state, prog))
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
    let mut scene = assemble(packing, params)?;
    let mut solver = Solver::new(params.dem());
    let log_path = out_dir.join(files::FORCE_LOG);

    let (mut state, mut prog, resumed) = match load_checkpoint(&ck_dir, &key) {
        Some((state, prog)) => (state, prog, true),
        None => {
            let mut state = std::mem::take(&mut scene.state);
            let est = solver.prepare(&mut state)?;
            let settle_done = p.settle_time_s <= 0.0;
            if !settle_done {
                // Settling under gravity with the probe at rest above the sample.
                if let Some(pr) = state.probe.as_mut() {
                    pr.velocity_m_s = Default::default();
                }
            }
            let mut prog = CheckpointProgress {
                scene_version: SCENE_VERSION,
                key: key.clone(),
                state_file: String::new(),
                settle_done,
                settle_steps: 0,
                push_steps: 0,
                records: 0,
                next_snapshot: 0,
                pvd: Vec::new(),
                initial_clump_m: Vec::new(),
                initial_spheres: Vec::new(),
                top_z_m: scene.top_z_m,
                push_start_time_s: state.time_s,
                critical_time_step_s: est.critical_s,
                first_contact_depth_m: None,
                wall_time_s: 0.0,
            };
            if settle_done {
                record_push_start(&mut prog, &state);
            }
            let _ = std::fs::remove_dir_all(&ck_dir);
            (state, prog, false)
        }
    };
    // A checkpoint taken during the push already has its force log.
    let resumed_in_push = resumed && prog.settle_done;
    let mut last_ck = Instant::now();
    let started = Instant::now();
    let wall_before = prog.wall_time_s;
    let mut steps_this_call = 0u64;
    let mut completed = true;
    let checkpoint_due = |steps_this_call: u64, last_ck: &Instant| -> (bool, bool) {
        let stop_now = p.stop_after_steps.is_some_and(|n| steps_this_call >= n);
        let ck_due = p.checkpoint_interval_s > 0.0
            && last_ck.elapsed().as_secs_f64() >= p.checkpoint_interval_s;
        (stop_now, ck_due)
    };

    // Settling (resumable: the checkpoint records the steps done).
    if !prog.settle_done {
        let n = (p.settle_time_s / state.time_step_s).ceil() as u64;
        progress.begin("settling", n);
        progress.advance(prog.settle_steps.min(n));
        while prog.settle_steps < n {
            let (stop_now, ck_due) = checkpoint_due(steps_this_call, &last_ck);
            if stop_now || ck_due {
                prog.wall_time_s = wall_before + started.elapsed().as_secs_f64();
                save_checkpoint(&ck_dir, &state, &prog)?;
                last_ck = Instant::now();
                if stop_now {
                    completed = false;
                    break;
                }
            }
            solver.step(&mut state)?;
            steps_this_call += 1;
            prog.settle_steps += 1;
            if prog.settle_steps % 1000 == 0 {
                progress.advance(1000);
            }
        }
        if completed {
            // Re-place the probe above the settled top and start the push from there.
            let top = spheres_of(&state)
                .iter()
                .map(|(c, r)| c[2] + r)
                .fold(f64::NEG_INFINITY, f64::max);
            prog.top_z_m = top;
            if let Some(pr) = state.probe.as_mut() {
                pr.velocity_m_s = [0.0, 0.0, -p.probe_speed_m_per_s].into();
                pr.tip_position_m[2] = top + scene.start_gap_m;
            }
            state.verlet.dirty = true;
            prog.settle_done = true;
            record_push_start(&mut prog, &state);
        }
    }
    if !completed {
        prog.wall_time_s = wall_before + started.elapsed().as_secs_f64();
        return Ok(summary_so_far(false, resumed, &prog, &state, &scene, 0.0));
    }
    let mut log = if resumed_in_push {
        ForceLogWriter::resume(&log_path, prog.records)?
    } else {
        ForceLogWriter::create(&log_path)?
    };
    scene.top_z_m = prog.top_z_m;
    let top = prog.top_z_m;
    let target = scene.target_depth_m;
    let gap = scene.start_gap_m;
    let dt = state.time_step_s;
    let n_snap = p.snapshot_count;
    let snapshot_depth = |k: u32| -> f64 {
        if n_snap <= 1 {
            target
        } else if k == 0 {
            f64::NEG_INFINITY
        } else {
            -gap + (target + gap) * k as f64 / (n_snap - 1) as f64
        }
    };
    let total_steps = ((target + gap) / (p.probe_speed_m_per_s * dt)).ceil() as u64;
    progress.begin("penetration", total_steps);
    progress.advance(prog.push_steps.min(total_steps));
    loop {
        let depth = top - tip_z(&state);
        while prog.next_snapshot < n_snap && depth >= snapshot_depth(prog.next_snapshot) {
            write_snapshot_files(out_dir, prog.next_snapshot, &scene, &state, &mut prog.pvd)?;
            prog.next_snapshot += 1;
        }
        if depth >= target {
            break;
        }
        let (stop_now, ck_due) = checkpoint_due(steps_this_call, &last_ck);
        if stop_now || ck_due {
            log.flush()?;
            prog.records = log.records;
            prog.wall_time_s = wall_before + started.elapsed().as_secs_f64();
            save_checkpoint(&ck_dir, &state, &prog)?;
            last_ck = Instant::now();
            if stop_now {
                completed = false;
                break;
            }
        }
        let t = state.time_s;
        solver.step(&mut state)?;
        steps_this_call += 1;
        prog.push_steps += 1;
        let f = state
            .probe
            .as_ref()
            .map(|pr| pr.force_n)
            .unwrap_or([0.0; 3]);
        if prog.first_contact_depth_m.is_none() && f.iter().any(|&x| x != 0.0) {
            prog.first_contact_depth_m = Some(depth);
        }
        log.push(ForceRecord {
            time_s: t,
            depth_m: depth,
            force_n: [f[0] as f32, f[1] as f32, f[2] as f32],
            broken_bonds: state.bond_breaks.len() as u32,
        })?;
        if prog.push_steps % 1000 == 0 {
            progress.advance(1000);
        }
    }
    log.flush()?;
    drop(log);
    prog.records = prog.push_steps;
    prog.wall_time_s = wall_before + started.elapsed().as_secs_f64();
    let mut written = vec![log_path.clone()];

    // The summary as far as the push goes; the post-processed fields are filled in below.
    let mut summary = summary_so_far(
        completed,
        resumed,
        &prog,
        &state,
        &scene,
        top - tip_z(&state),
    );
    if !completed {
        summary.files = written;
        return Ok(summary);
    }

    // --- outputs -------------------------------------------------------------------------
    let records = read_force_log(&log_path)?;
    let depth_mm: Vec<f64> = records.iter().map(|r| r.depth_m * 1e3).collect();
    let fz: Vec<f64> = records.iter().map(|r| r.force_n[2] as f64).collect();
    let binned = bin_to_spacing(&depth_mm, &fz, p.smp_spacing_mm)?;
    let binned_path = out_dir.join(files::FORCE_BINNED);
    snowpen_post::profile::write_samples_csv(&binned_path, &binned.distance_mm, &binned.force_n)?;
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
    let final_clump: Vec<[f64; 3]> = state
        .clumps
        .position_m
        .iter()
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let (initial_near, final_near) = near_axis(&scene, &prog.initial_clump_m, &final_clump);
    let disp = snowpen_post::sim::radial_displacements(&initial_near, &final_near, scene.axis_xy_m);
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
    let binned_disp = snowpen_post::sim::bin_by_radius(&disp, 0.5 * scene.probe_radius_m);
    let decay = snowpen_post::sim::decay_radius(&binned_disp, scene.probe_radius_m, 0.05);

    // Plots.
    let window = p.moving_average_samples.min(binned.force_n.len().max(1));
    written.extend(snowpen_post::sim::plot_force_depth(
        &binned.distance_mm,
        &binned.force_n,
        window,
        "simulated penetration: force on the probe",
        &out_dir.join("penetration_force"),
    )?);
    written.extend(snowpen_post::sim::plot_broken_bonds(
        &break_depth_mm,
        target * 1e3,
        &out_dir.join("penetration_broken_bonds"),
    )?);
    written.extend(snowpen_post::sim::plot_displacement(
        &disp,
        scene.probe_radius_m,
        &out_dir.join("penetration_displacement"),
    )?);
    let final_spheres = spheres_of(&state);
    let centres = |v: &[([f64; 3], f64)]| v.iter().map(|(c, _)| *c).collect::<Vec<_>>();
    let (c0, c1) = near_axis(
        &scene,
        &centres(&prog.initial_spheres),
        &centres(&final_spheres),
    );
    let with_radius = |c: Vec<[f64; 3]>, v: &[([f64; 3], f64)]| -> Vec<([f64; 3], f64)> {
        c.into_iter().zip(v).map(|(c, (_, r))| (c, *r)).collect()
    };
    written.extend(snowpen_post::sim::plot_slice(
        &with_radius(c0, &prog.initial_spheres),
        &with_radius(c1, &final_spheres),
        scene.axis_xy_m[1],
        &out_dir.join("penetration_slice"),
    )?);

    // ParaView series.
    let pvd_path = out_dir.join(files::PVD);
    let entries: Vec<PvdEntry> = prog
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

#[cfg(test)]
mod checkpoint_tests {
    use super::*;

    fn progress(push_steps: u64) -> CheckpointProgress {
        CheckpointProgress {
            scene_version: SCENE_VERSION,
            key: "k".into(),
            state_file: String::new(),
            settle_done: true,
            settle_steps: 0,
            push_steps,
            records: push_steps,
            next_snapshot: 0,
            pvd: Vec::new(),
            initial_clump_m: Vec::new(),
            initial_spheres: Vec::new(),
            top_z_m: 0.0,
            push_start_time_s: 0.0,
            critical_time_step_s: 1e-8,
            first_contact_depth_m: None,
            wall_time_s: 0.0,
        }
    }

    /// Regression: a kill between writing the new state and replacing `progress.json` used to
    /// pair the old progress with the new state (both had fixed names).
    #[test]
    fn kill_between_state_and_progress_resumes_a_consistent_pair() {
        let dir = tempfile::tempdir().unwrap();
        let state = State {
            step_count: 100,
            ..State::default()
        };
        save_checkpoint(dir.path(), &state, &progress(100)).unwrap();
        // Simulate the next checkpoint dying after its state file was written.
        let later = State {
            step_count: 200,
            ..State::default()
        };
        later
            .save_checkpoint(&dir.path().join("state-000000000200.json"))
            .unwrap();
        let (loaded, prog) = load_checkpoint(dir.path(), "k").unwrap();
        assert_eq!(prog.push_steps, 100);
        assert_eq!(loaded.step_count, 100);
        // A completed checkpoint replaces the pair and removes unreferenced states.
        save_checkpoint(dir.path(), &later, &progress(200)).unwrap();
        let (loaded, prog) = load_checkpoint(dir.path(), "k").unwrap();
        assert_eq!((loaded.step_count, prog.push_steps), (200, 200));
        let states: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with("state"))
            .collect();
        assert_eq!(states.len(), 1);
        // A different key is not resumed.
        assert!(load_checkpoint(dir.path(), "other").is_none());
    }
}
