//! Hard cases of the penetration DEM (issue 8): every case must end stable, or stopped with an
//! error whose message names the cause — never NaN, never silent garbage.
//!
//! Each test assembles a scene with `snowpen_penetration::assemble` (or runs the whole
//! `run_penetration`), drives the `snowpen-dem` solver itself so that every step can be checked
//! (finite positions, velocities, forces and energy budget; kinetic energy bounded by the initial
//! mechanical energy plus the work put in), and asserts the outcome expected for the case.
//! Run: `cargo test -p snowpen-penetration --test hard_cases` (add `-- --nocapture` for the numbers).

use snowpen_core::{Clump, NoProgress, Packing, PackingBond, Sphere, ICE_DENSITY_KG_M3};
use snowpen_dem::{DemError, DemParams, EnergyBudget, Solver, State, ValidDemParams};
use snowpen_penetration::forcelog::read_force_log;
use snowpen_penetration::run::files;
use snowpen_penetration::{assemble, run_penetration, RunControl, Scene, SceneError, SceneParams};
use std::f64::consts::PI;

mod geometry_and_resolution;
mod time_step_and_energy;

// ---------------------------------------------------------------------------------------------
// Sample builders
// ---------------------------------------------------------------------------------------------

/// One single-sphere clump of ice (mass and inertia of a solid sphere).
fn sphere_clump(p: &mut Packing, id: u32, c: [f64; 3], r: f64) {
    let m = 4.0 / 3.0 * PI * r * r * r * ICE_DENSITY_KG_M3;
    let i = 0.4 * m * r * r;
    p.spheres.push(Sphere {
        center_m: c,
        radius_m: r,
        clump: id,
    });
    p.clumps.push(Clump {
        id,
        mass_kg: m,
        center_of_mass_m: c,
        principal_moments_kg_m2: [i; 3],
        principal_axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    });
}

/// An n × n × n simple-cubic lattice of touching single-sphere grains of radius `r` (lowest
/// corner sphere at (r, r, r)), spacing `spacing × 2r`; every touching neighbour pair bonded
/// with area 0.1 r² if `bonded`. With odd n a sphere column lies on the probe axis.
fn lattice(r: f64, n: usize, spacing: f64, bonded: bool) -> Packing {
    let mut p = Packing::default();
    let idx = |x: usize, y: usize, z: usize| (z * n + y) * n + x;
    let a = 2.0 * r * spacing;
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let c = [r + a * x as f64, r + a * y as f64, r + a * z as f64];
                sphere_clump(&mut p, idx(x, y, z) as u32 + 1, c, r);
            }
        }
    }
    if bonded {
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let i = idx(x, y, z);
                    for (dx, dy, dz) in [(1, 0, 0), (0, 1, 0), (0, 0, 1)] {
                        let (x2, y2, z2) = (x + dx, y + dy, z + dz);
                        if x2 < n && y2 < n && z2 < n {
                            let j = idx(x2, y2, z2);
                            p.bonds.push(PackingBond {
                                a: i as u32 + 1,
                                b: j as u32 + 1,
                                area_m2: 0.1 * r * r,
                                sphere_pairs: vec![(i as u32, j as u32)],
                            });
                        }
                    }
                }
            }
        }
    }
    p
}

/// Synthetic sample (10 µm voxels, cube of `n` voxels) → packing (true labels and bonds of the
/// generator, grain properties from the voxels, default packing rule).
fn synth_packing(
    preset: snowpen_synth::Preset,
    n: usize,
    density_kg_m3: f64,
    grain_radius_um: f64,
    d: f64,
    r_min_vox: f64,
) -> Packing {
    let mut sp = snowpen_synth::SynthParams::preset(preset);
    sp.shape_zyx_vox = [n; 3];
    sp.voxel_size_um = 10.0;
    sp.density_kg_m3 = density_kg_m3;
    sp.mean_grain_radius_um = grain_radius_um;
    sp.seed = 7;
    let valid = sp.check().expect("valid synth parameters");
    let micro = snowpen_synth::generate_microstructure(&valid, &NoProgress).expect("synth sample");
    let grains =
        snowpen_packing::rigid::grain_props_from_labels(&micro.labels).expect("isotropic grid");
    let input = snowpen_packing::PackingInput {
        labels: &micro.labels,
        grains: &grains,
        bonds: &micro.bonds,
    };
    let pp = snowpen_packing::PackingParams {
        deletion_rate: d,
        r_min_vox,
        ..Default::default()
    }
    .check()
    .expect("valid packing parameters");
    snowpen_packing::run(&input, &pp, &NoProgress)
        .expect("packing")
        .packing
}

/// Scene parameters of a short, fast push (E = 1e7 Pa, 0.5 m/s, 60 µm deep).
fn quick_params() -> SceneParams {
    SceneParams {
        young_modulus_pa: 1e7,
        cohesion_pa: 1e5,
        probe_speed_m_per_s: 0.5,
        target_depth_m: Some(60e-6),
        snapshot_count: 2,
        moving_average_samples: 5,
        smp_spacing_mm: 0.002,
        run: RunControl {
            checkpoint_interval_s: 0.0,
            ..RunControl::default()
        },
        ..SceneParams::default()
    }
}

// ---------------------------------------------------------------------------------------------
// Checked driver
// ---------------------------------------------------------------------------------------------

/// What a checked push measured.
#[derive(Debug)]
struct Pushed {
    /// Steps taken (including the failing one, if any).
    steps: u64,
    /// Largest kinetic energy seen [J].
    max_kinetic_j: f64,
    /// Largest value of kinetic − (initial mechanical energy + work in) seen [J] (≤ 0 if the
    /// kinetic energy stays within the energy put in).
    max_kinetic_excess_j: f64,
    /// Initial mechanical energy (kinetic + elastic after the first step) [J].
    initial_mechanical_j: f64,
    /// Largest |residual − initial residual| seen [J] (energy-budget closure).
    max_residual_drift_j: f64,
    /// Largest |work in| seen [J].
    max_work_j: f64,
    /// Probe force after each successful step [N].
    probe_force_n: Vec<[f64; 3]>,
    /// Tip height at which each of those forces was evaluated (before the step's move) [m].
    tip_z_m: Vec<f64>,
    /// Largest clump speed seen [m/s].
    max_speed_m_s: f64,
    /// The state after the last step.
    state: State,
    /// The top of the sample at the start [m].
    top_z_m: f64,
    /// Ok, or the error that stopped the run.
    result: Result<(), DemError>,
}

fn all_finite(state: &State) -> Result<(), String> {
    let c = &state.clumps;
    for k in 0..c.len() {
        let v = [
            c.position_m[k],
            c.velocity_m_s[k],
            c.angular_velocity_rad_s[k],
            c.force_n[k],
            c.torque_n_m[k],
        ];
        if v.iter().any(|x| x.iter().any(|y| !y.is_finite())) {
            return Err(format!("clump {k}: non-finite state {v:?}"));
        }
    }
    let s = &state.spheres;
    for k in 0..s.len() {
        if s.position_m[k]
            .iter()
            .chain(s.velocity_m_s[k].iter())
            .any(|y| !y.is_finite())
        {
            return Err(format!("sphere {k}: non-finite position or velocity"));
        }
    }
    for list in [&state.contacts, &state.boundary_contacts] {
        for (k, o) in list.output.iter().enumerate() {
            if o.force_n.iter().any(|y| !y.is_finite()) || !o.overlap_m.is_finite() {
                return Err(format!("contact {k}: non-finite force {:?}", o.force_n));
            }
        }
    }
    if let Some(p) = &state.probe {
        if p.force_n
            .iter()
            .chain(p.tip_position_m.iter())
            .any(|y| !y.is_finite())
        {
            return Err(format!("probe: non-finite force {:?}", p.force_n));
        }
    }
    let e: &EnergyBudget = &state.energy;
    let parts = [
        e.kinetic_j,
        e.elastic_j,
        e.friction_dissipated_j,
        e.damping_dissipated_j,
        e.released_at_deletion_j,
        e.gravity_work_j,
        e.probe_work_j,
        e.wall_work_j,
        e.kinematic_work_j,
    ];
    if parts.iter().any(|x| !x.is_finite()) {
        return Err(format!("non-finite energy budget {e:?}"));
    }
    Ok(())
}

/// Pushes the probe of `scene` until its tip is `target_depth_m` below the top or `max_steps`
/// were taken, checking every successful step for finiteness (panics with the culprit if not:
/// that would be silent garbage).
fn push(scene: Scene, dem: &ValidDemParams, max_steps: u64) -> Pushed {
    let top = scene.top_z_m;
    let target = scene.target_depth_m;
    let mut state = scene.state;
    let mut solver = Solver::new(dem);
    let mut out = Pushed {
        steps: 0,
        max_kinetic_j: 0.0,
        max_kinetic_excess_j: f64::NEG_INFINITY,
        initial_mechanical_j: 0.0,
        max_residual_drift_j: 0.0,
        max_work_j: 0.0,
        probe_force_n: Vec::new(),
        tip_z_m: Vec::new(),
        max_speed_m_s: 0.0,
        state: State::new(),
        top_z_m: top,
        result: Ok(()),
    };
    if let Err(e) = solver.prepare(&mut state) {
        out.state = state;
        out.result = Err(e);
        return out;
    }
    while out.steps < max_steps {
        let tip = state.probe.as_ref().map(|p| p.tip_position_m[2]).unwrap();
        if top - tip >= target {
            break;
        }
        let r = solver.step(&mut state);
        out.steps += 1;
        if let Err(e) = r {
            out.result = Err(e);
            break;
        }
        if let Err(what) = all_finite(&state) {
            panic!("step {} returned Ok with {what}", out.steps);
        }
        let e = state.energy;
        if out.steps == 1 {
            out.initial_mechanical_j = e.kinetic_j + e.elastic_j;
        }
        let work = e.input_work_j();
        out.max_work_j = out.max_work_j.max(work.abs());
        out.max_kinetic_j = out.max_kinetic_j.max(e.kinetic_j);
        out.max_kinetic_excess_j = out
            .max_kinetic_excess_j
            .max(e.kinetic_j - (out.initial_mechanical_j + work));
        out.max_residual_drift_j = out
            .max_residual_drift_j
            .max((e.residual_j() - e.initial_residual_j).abs());
        for v in &state.clumps.velocity_m_s {
            out.max_speed_m_s = out.max_speed_m_s.max(v.norm());
        }
        out.probe_force_n
            .push(state.probe.as_ref().unwrap().force_n);
        out.tip_z_m.push(tip);
    }
    out.state = state;
    out
}

fn assemble_push(packing: &Packing, params: &SceneParams, max_steps: u64) -> Pushed {
    let valid = params.check().expect("valid scene parameters");
    let scene = assemble(packing, &valid).expect("scene assembles");
    push(scene, valid.dem(), max_steps)
}

/// The checks every stable run must pass: it reached the target, the kinetic energy stayed
/// within the initial mechanical energy plus the work put in (up to the budget's drift), and the
/// energy budget closed to `closure` of the energy scale.
fn assert_stable(name: &str, r: &Pushed, closure: f64) {
    let e = &r.state.energy;
    eprintln!(
        "{name}: steps {}, dt {:.3e} s, result {:?}, spheres {}, max KE {:.3e} J, KE excess {:.3e} J, \
         E0 {:.3e} J, max |W| {:.3e} J, residual drift {:.3e} J, max speed {:.3e} m/s, \
         max Fz {:.3e} N, breaks {}, damping {:.3e} J",
        r.steps,
        r.state.time_step_s,
        r.result.as_ref().err().map(|e| e.to_string()),
        r.state.spheres.len(),
        r.max_kinetic_j,
        r.max_kinetic_excess_j,
        r.initial_mechanical_j,
        r.max_work_j,
        r.max_residual_drift_j,
        r.max_speed_m_s,
        r.probe_force_n.iter().map(|f| f[2]).fold(0.0, f64::max),
        r.state.bond_breaks.len(),
        e.damping_dissipated_j,
    );
    if let Err(err) = &r.result {
        panic!("{name}: expected a stable run, got: {err}");
    }
    let tip = r.state.probe.as_ref().unwrap().tip_position_m[2];
    assert!(
        r.top_z_m - tip > 0.0,
        "{name}: the push did not reach the sample"
    );
    let scale = r.initial_mechanical_j + r.max_work_j;
    assert!(
        scale.is_finite() && scale > 0.0,
        "{name}: energy scale {scale}"
    );
    assert!(
        r.max_residual_drift_j <= closure * scale,
        "{name}: energy budget drifts by {:e} J of {scale:e} J",
        r.max_residual_drift_j
    );
    assert!(
        r.max_kinetic_excess_j <= closure * scale,
        "{name}: kinetic energy exceeds the energy put in by {:e} J (scale {scale:e} J)",
        r.max_kinetic_excess_j
    );
}

/// Lowest-level check on a run's recorded force log: every record finite, one per push step.
fn assert_force_log_finite(dir: &std::path::Path, push_steps: u64) {
    let log = read_force_log(&dir.join(files::FORCE_LOG)).expect("force log reads back");
    assert_eq!(log.len() as u64, push_steps);
    assert!(log.iter().all(|r| r.time_s.is_finite()
        && r.depth_m.is_finite()
        && r.force_n.iter().all(|f| f.is_finite())));
}

fn rg32() -> Packing {
    synth_packing(snowpen_synth::Preset::Rg, 32, 300.0, 60.0, 0.75, 1.0)
}

/// Mean probe F_z over the second half of the recorded steps [N].
fn late_mean_force_n(r: &Pushed) -> f64 {
    let n = r.probe_force_n.len();
    let late = &r.probe_force_n[n / 2..];
    late.iter().map(|f| f[2]).sum::<f64>() / late.len().max(1) as f64
}

/// Checks F_z(s) = k·s on a free sphere of radius `radius_m` resting on the bottom wall under a
/// probe whose axis passes through its centre (probe–sphere and wall–sphere springs E·R in
/// series: k = E·R/2), within the inertial oscillation bound of constant-speed loading from rest,
/// and that the lateral force and the lateral motion of the sphere vanish.
fn assert_series_spring_on_axis(name: &str, r: &Pushed, radius_m: f64, e_pa: f64, v: f64) {
    let m = 4.0 / 3.0 * PI * radius_m.powi(3) * ICE_DENSITY_KG_M3;
    let (kp, kw) = (e_pa * radius_m, e_pa * radius_m);
    let k = kp * kw / (kp + kw);
    let omega = ((kp + kw) / m).sqrt();
    let amplitude = kp * kp * v / ((kp + kw) * omega);
    let top = 2.0 * radius_m;
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for (f, &tip) in r.probe_force_n.iter().zip(&r.tip_z_m) {
        let s = top - tip;
        if s < 0.0 {
            assert_eq!(*f, [0.0; 3], "{name}: force before contact");
            continue;
        }
        let dev = (f[2] - k * s).abs();
        worst = worst.max(dev / amplitude);
        assert!(
            dev <= 1.5 * amplitude + 1e-3 * k * s,
            "{name}: s = {s:e} m: F_z = {} N, k·s = {} N (oscillation bound {amplitude:e} N)",
            f[2],
            k * s
        );
        assert!(
            f[0].abs() <= 1e-9 * f[2].abs() && f[1].abs() <= 1e-9 * f[2].abs(),
            "{name}: lateral force {f:?} on an axisymmetric contact"
        );
        checked += 1;
    }
    let c = r.state.clumps.position_m[0];
    assert!(
        (c[0] - radius_m).abs() < 1e-12 && (c[1] - radius_m).abs() < 1e-12,
        "{name}: the sphere moved sideways to {c:?}"
    );
    eprintln!(
        "{name}: k = {k:e} N/m, {checked} steps in contact, worst |F − k s| = {worst:.3} × bound {amplitude:e} N"
    );
    assert!(checked > 30, "{name}: only {checked} steps in contact");
}

fn single_sphere(radius_m: f64) -> Packing {
    let mut p = Packing::default();
    sphere_clump(&mut p, 1, [radius_m; 3], radius_m);
    p
}
