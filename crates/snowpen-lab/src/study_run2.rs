//! The reference study's run 2 as a benchmark (issue 15 item 4, `cargo xtask bench study-run2`,
//! `examples/bench_study_run2.rs`).
//!
//! The sample is a synthetic RG volume at 10 µm, 5 mm × 5 mm × 10 mm at full size (two 500³
//! cubes), ice density 190 kg m⁻³, mean grain radius 150 µm; it goes through the real chain
//! (synth → segment → grains → packing) in a run directory with the stage cache, so a rerun
//! reuses every stage. The packing is made at the study's choice (D = 0.8, R_min = 8 voxels) and
//! at snowpen's defaults. The penetration is the study's run 2: a 60° cone of 1.25 mm diameter at
//! 20 mm/s pushed 9.8 mm, damping 0.2, time-step safety 0.5, μ = 0.2, σ = 1 MPa, side walls.
//!
//! Two layouts of the 10 mm column:
//! - [`Layout::Tall`] (default): one synthetic volume of 1000 × 500 × 500 voxels (z, y, x). The
//!   generator is statistically homogeneous (random sequential addition towards uniformly drawn
//!   points of the whole box, `docs/synth.md`), so one tall volume is two cubes without the cut
//!   between them; the bench reports the sphere count of each half to show it.
//! - [`Layout::Stack`]: one 500³ cube, its packing stacked twice by the dem stage
//!   (`dem.stack_copies = 2`, no bonds between the copies), as the study stacked two scans; the
//!   two halves are then the same grains.
//!
//! A smaller `edge_vox` (e.g. 100: 1 mm × 1 mm × 2 mm) scales the sample, the probe and the push
//! depth by `edge_vox / 500` and keeps everything else: the quick end-to-end check of the bench.
//!
//! The library part here builds the configurations and does the arithmetic (push steps to a
//! depth, the extrapolation of a measured throughput to the whole run); the example drives the
//! pipeline and the penetration runs.

use anyhow::{bail, Result};
use snowpen::config::Config;
use snowpen_dem::solver::probe_distance;
use snowpen_dem::V3;
use snowpen_penetration::SceneParams;

/// Edge of one cube at full size [voxels] (5 mm at 10 µm).
pub const FULL_EDGE_VOX: usize = 500;
/// Voxel size [µm].
pub const VOXEL_SIZE_UM: f64 = 10.0;
/// Ice density of the sample [kg m⁻³] (the study's 180–200).
pub const DENSITY_KG_M3: f64 = 190.0;
/// Mean grain radius [µm].
pub const MEAN_GRAIN_RADIUS_UM: f64 = 150.0;
/// Probe base radius at full size [m] (a cone of 1.25 mm diameter).
pub const FULL_PROBE_RADIUS_M: f64 = 0.625e-3;
/// Push depth below the surface under the probe at full size [m].
pub const FULL_PUSH_DEPTH_M: f64 = 9.8e-3;
/// Probe speed [m/s] (the SMP's 20 mm/s).
pub const PROBE_SPEED_M_PER_S: f64 = 0.02;
/// Steps the study needed for run 2.
pub const STUDY_STEPS: u64 = 7_400_000;
/// Wall time the study needed for run 2 [h].
pub const STUDY_WALL_H: f64 = 75.0;

/// How the 10 mm column is made (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// One volume of 2·edge × edge × edge voxels.
    Tall,
    /// One cube of edge³, stacked twice by the dem stage.
    Stack,
}

impl std::str::FromStr for Layout {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "tall" => Ok(Layout::Tall),
            "stack" => Ok(Layout::Stack),
            _ => bail!("layout `{s}`: expected `tall` or `stack`"),
        }
    }
}

/// Which packing parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PackingChoice {
    /// The study's: deletion rate D = 0.8, R_min = 8 voxels.
    Study,
    /// snowpen's defaults (`snowpen config`).
    Default,
}

impl PackingChoice {
    /// Name in tables and directory names.
    pub fn name(self) -> &'static str {
        match self {
            PackingChoice::Study => "study",
            PackingChoice::Default => "default",
        }
    }
}

impl std::str::FromStr for PackingChoice {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "study" => Ok(PackingChoice::Study),
            "default" => Ok(PackingChoice::Default),
            _ => bail!("packing `{s}`: expected `study` or `default`"),
        }
    }
}

/// The sample: cube edge, layout, seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Edge of one cube [voxels]; 500 at full size.
    pub edge_vox: usize,
    /// How the column is made.
    pub layout: Layout,
    /// Seed of the synthetic sample.
    pub seed: u64,
}

impl Sample {
    /// Length scale against the full size (`edge_vox / 500`).
    pub fn scale(&self) -> f64 {
        self.edge_vox as f64 / FULL_EDGE_VOX as f64
    }

    /// Shape of the synthetic volume (z, y, x) [voxels].
    pub fn synth_shape_zyx_vox(&self) -> [usize; 3] {
        let e = self.edge_vox;
        match self.layout {
            Layout::Tall => [2 * e, e, e],
            Layout::Stack => [e, e, e],
        }
    }

    /// Probe base radius [m].
    pub fn probe_radius_m(&self) -> f64 {
        FULL_PROBE_RADIUS_M * self.scale()
    }

    /// Push depth [m].
    pub fn push_depth_m(&self) -> f64 {
        FULL_PUSH_DEPTH_M * self.scale()
    }
}

/// The chain's configuration (synth → packing, and the dem section of the full run 2).
pub fn chain_config(sample: &Sample, packing: PackingChoice) -> Result<Config> {
    let mut c = Config::new();
    let [z, y, x] = sample.synth_shape_zyx_vox();
    let mut set = |k: &str, v: String| c.set(&format!("{k}={v}"));
    set("synth.preset", "\"RG\"".into())?;
    set("synth.shape_zyx_vox", format!("[{z}, {y}, {x}]"))?;
    set("synth.voxel_size_um", format!("{VOXEL_SIZE_UM:?}"))?;
    set("synth.density_kg_m3", format!("{DENSITY_KG_M3:?}"))?;
    set(
        "synth.mean_grain_radius_um",
        format!("{MEAN_GRAIN_RADIUS_UM:?}"),
    )?;
    set("synth.seed", sample.seed.to_string())?;
    if packing == PackingChoice::Study {
        set("packing.deletion_rate", "0.8".into())?;
        set("packing.r_min_vox", "8.0".into())?;
    }
    // The study's run 2; the defaults of the dem stage are the study's where it states them,
    // written out here so that a change of a default does not change this benchmark.
    set(
        "dem.probe_radius_m",
        format!("{:?}", sample.probe_radius_m()),
    )?;
    set("dem.probe_apex_angle_deg", "60.0".into())?;
    set(
        "dem.probe_speed_m_per_s",
        format!("{PROBE_SPEED_M_PER_S:?}"),
    )?;
    set("dem.target_depth_m", format!("{:?}", sample.push_depth_m()))?;
    set("dem.damping", "0.2".into())?;
    set("dem.time_step_safety", "0.5".into())?;
    set("dem.friction_coefficient", "0.2".into())?;
    set("dem.cohesion_pa", "1000000.0".into())?;
    set("dem.side_walls", "true".into())?;
    set("dem.lateral_periodic", "false".into())?;
    // The whole run is known to be long: the cost guard prints its estimate and goes on.
    set("dem.max_estimated_wall_time_h", "inf".into())?;
    if sample.layout == Layout::Stack {
        set("dem.stack_copies", "2".into())?;
    }
    Ok(c)
}

/// A remedy configuration of the penetration (on top of [`chain_config`]'s `[dem]`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Remedies {
    /// `dem.mass_scaling_step_factor` (None: no mass scaling).
    pub mass_scaling_step_factor: Option<f64>,
    /// `dem.active_zone`.
    pub active_zone: bool,
    /// `dem.sleep_force_n` with the active zone (None: the DEM's default).
    pub sleep_force_n: Option<f64>,
    /// `dem.active_zone_radius_factor` with the active zone (None: the stage's default).
    pub active_zone_radius_factor: Option<f64>,
}

impl Remedies {
    /// Short name: `base`, `ms2`, `zone`, `ms2+zone`.
    pub fn name(&self) -> String {
        let mut parts = Vec::new();
        if let Some(f) = self.mass_scaling_step_factor {
            parts.push(format!("ms{f}"));
        }
        if self.active_zone {
            parts.push("zone".to_string());
        }
        if parts.is_empty() {
            "base".into()
        } else {
            parts.join("+")
        }
    }

    /// The `--set` assignments of this remedy.
    pub fn assignments(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(f) = self.mass_scaling_step_factor {
            v.push(format!("dem.mass_scaling_step_factor={f:?}"));
        }
        if self.active_zone {
            v.push("dem.active_zone=true".into());
            if let Some(f) = self.sleep_force_n {
                v.push(format!("dem.sleep_force_n={f:?}"));
            }
            if let Some(f) = self.active_zone_radius_factor {
                v.push(format!("dem.active_zone_radius_factor={f:?}"));
            }
        }
        v
    }
}

/// The dem parameters of a measurement run: the chain's `[dem]`, the remedies, no checkpoints,
/// `snapshot_count` VTU snapshots, stopped after `stop_after_steps` (None: the whole push).
pub fn dem_params(
    config: &Config,
    remedies: &Remedies,
    stop_after_steps: Option<u64>,
    snapshot_count: u32,
) -> Result<SceneParams> {
    let mut c = config.clone();
    for a in remedies.assignments() {
        c.set(&a)?;
    }
    let mut p = snowpen::stages::dem::params(&c)?;
    p.run.stop_after_steps = stop_after_steps;
    p.run.checkpoint_interval_s = 0.0;
    p.snapshot_count = snapshot_count;
    Ok(p)
}

/// Push steps from the start until the tip is `depth_m` below the surface under the probe, for a
/// run whose first step left the tip at `depth_after_first_step_m` (negative: above the surface,
/// by the start gap less one advance) and advances `v·Δt` per step. Assumes the step stays Δt
/// (a lowering makes the run reach less deep in these steps).
pub fn push_steps_to_depth(
    depth_m: f64,
    depth_after_first_step_m: f64,
    speed_m_per_s: f64,
    time_step_s: f64,
) -> Result<u64> {
    let advance = speed_m_per_s * time_step_s;
    if !(advance > 0.0 && advance.is_finite()) {
        bail!("the probe advance per step v·Δt = {advance} m is not positive");
    }
    if !depth_m.is_finite() {
        bail!("depth {depth_m} m is not finite");
    }
    let more = ((depth_m - depth_after_first_step_m) / advance)
        .ceil()
        .max(0.0);
    Ok(1 + more as u64)
}

/// A measured throughput extrapolated to the whole run.
#[derive(Debug, Clone, PartialEq)]
pub struct Extrapolation {
    /// Measured wall time per sphere-step [ns].
    pub ns_per_sphere_step: f64,
    /// Measured wall time per step [s].
    pub wall_per_step_s: f64,
    /// Whole-run wall time at that cost per step [h].
    pub whole_run_wall_h: f64,
    /// The study's wall time over this one (> 1: faster than the study).
    pub speedup_over_study: f64,
}

/// Extrapolates `steps_measured` steps of `spheres` spheres that took `loop_wall_s` to the
/// `run_steps` of the whole run, at the same cost per step.
pub fn extrapolate(
    loop_wall_s: f64,
    steps_measured: u64,
    spheres: usize,
    run_steps: u64,
) -> Result<Extrapolation> {
    if steps_measured == 0 || spheres == 0 || !loop_wall_s.is_finite() || loop_wall_s < 0.0 {
        bail!("nothing measured ({steps_measured} steps of {spheres} spheres in {loop_wall_s} s)");
    }
    let per_step = loop_wall_s / steps_measured as f64;
    let whole_h = per_step * run_steps as f64 / 3600.0;
    Ok(Extrapolation {
        ns_per_sphere_step: per_step * 1e9 / spheres as f64,
        wall_per_step_s: per_step,
        whole_run_wall_h: whole_h,
        speedup_over_study: STUDY_WALL_H / whole_h,
    })
}

/// Where the active zone keeps spheres awake over the push, from the geometry alone: at each tip
/// depth the fraction of spheres that lie within the zone radius of the probe (of its axis above
/// the tip, of the tip below it: the DEM's rule, `docs/dem.md`, applied to each sphere's centre
/// less its radius instead of each clump's), assuming everything outside sleeps. The measured
/// part of a push covers its first micrometres only; this says how the awake part grows after.
#[derive(Debug, Clone, PartialEq)]
pub struct ZoneGeometry {
    /// Awake fraction with the tip at the surface under the probe.
    pub at_start: f64,
    /// Awake fraction with the tip at the push depth.
    pub at_end: f64,
    /// Mean over tip depths evenly spaced from the surface to the push depth (the push runs at
    /// a constant speed, so this is the mean over its steps).
    pub mean: f64,
}

/// [`ZoneGeometry`] of spheres (`(centre, radius)` [m]) for a probe on the vertical axis through
/// `axis_xy_m`, the surface under it at `surface_z_m`, pushed `push_depth_m`, with zone radius
/// `zone_radius_m`, sampled at `samples` ≥ 2 depths.
pub fn zone_geometry(
    spheres: &[([f64; 3], f64)],
    axis_xy_m: [f64; 2],
    surface_z_m: f64,
    push_depth_m: f64,
    zone_radius_m: f64,
    samples: usize,
) -> Result<ZoneGeometry> {
    if spheres.is_empty() || samples < 2 {
        bail!("zone geometry needs spheres and at least 2 depths");
    }
    let awake = |tip_z: f64| {
        let n = spheres
            .iter()
            .filter(|(c, r)| {
                let d = probe_distance(
                    &V3::new(c[0], c[1], c[2]),
                    &V3::new(axis_xy_m[0], axis_xy_m[1], tip_z),
                );
                d - r <= zone_radius_m
            })
            .count();
        n as f64 / spheres.len() as f64
    };
    let f: Vec<f64> = (0..samples)
        .map(|k| awake(surface_z_m - push_depth_m * k as f64 / (samples - 1) as f64))
        .collect();
    // Trapezoidal mean over the evenly spaced depths.
    let inner: f64 = f[1..samples - 1].iter().sum();
    let mean = (0.5 * (f[0] + f[samples - 1]) + inner) / (samples - 1) as f64;
    Ok(ZoneGeometry {
        at_start: f[0],
        at_end: f[samples - 1],
        mean,
    })
}

impl ZoneGeometry {
    /// The mean awake fraction over the push of a run whose measured start had `measured`
    /// awake (its sphere-update fraction), assuming the part of the spheres outside the zone
    /// that stayed awake at the start, (measured − at_start) / (1 − at_start), stays that part
    /// of the outside all along.
    pub fn mean_awake(&self, measured: f64) -> f64 {
        let outside = if self.at_start < 1.0 {
            ((measured - self.at_start) / (1.0 - self.at_start)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.mean + outside * (1.0 - self.mean)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The configuration is the study's run 2, scaled by the edge, and the dem stage accepts it.
    #[test]
    fn chain_config_is_run2_scaled_and_valid() {
        let full = Sample {
            edge_vox: 500,
            layout: Layout::Tall,
            seed: 1,
        };
        let c = chain_config(&full, PackingChoice::Study).unwrap();
        let p = snowpen::stages::dem::params(&c).unwrap();
        assert_eq!(p.probe_radius_m, Some(0.625e-3));
        assert_eq!(p.target_depth_m, Some(9.8e-3));
        assert_eq!(p.probe_speed_m_per_s, 0.02);
        assert_eq!(
            (p.damping, p.time_step_safety, p.friction_coefficient),
            (0.2, 0.5, 0.2)
        );
        assert_eq!(p.cohesion_pa, 1e6);
        assert!(p.side_walls && !p.lateral_periodic && p.stack_copies == 1);
        p.check().unwrap();
        assert_eq!(
            c.get("synth.shape_zyx_vox").unwrap().to_string(),
            "[1000, 500, 500]"
        );
        assert_eq!(c.get("packing.r_min_vox").unwrap().as_float(), Some(8.0));
        // The default packing leaves the packing section alone.
        let d = chain_config(&full, PackingChoice::Default).unwrap();
        assert!(d.get("packing.r_min_vox").is_none());
        // A fifth of the edge: a fifth of the probe and of the push; stacked: one cube, two copies.
        let small = Sample {
            edge_vox: 100,
            layout: Layout::Stack,
            seed: 1,
        };
        let s = snowpen::stages::dem::params(&chain_config(&small, PackingChoice::Study).unwrap())
            .unwrap();
        assert!((s.probe_radius_m.unwrap() - 0.125e-3).abs() < 1e-15);
        assert!((s.target_depth_m.unwrap() - 1.96e-3).abs() < 1e-15);
        assert_eq!(s.stack_copies, 2);
        assert_eq!(small.synth_shape_zyx_vox(), [100, 100, 100]);
    }

    /// The remedies reach the dem parameters; the run control stays out of the stage's key.
    #[test]
    fn remedies_reach_the_scene_and_run_control_stays_out_of_the_key() {
        let c = chain_config(
            &Sample {
                edge_vox: 100,
                layout: Layout::Tall,
                seed: 3,
            },
            PackingChoice::Study,
        )
        .unwrap();
        let r = Remedies {
            mass_scaling_step_factor: Some(2.0),
            active_zone: true,
            sleep_force_n: Some(1e-6),
            active_zone_radius_factor: None,
        };
        assert_eq!(r.name(), "ms2+zone");
        assert_eq!(Remedies::default().name(), "base");
        let p = dem_params(&c, &r, Some(10), 0).unwrap();
        assert_eq!(p.mass_scaling_step_factor, Some(2.0));
        assert!(p.active_zone);
        assert_eq!(p.sleep_force_n, Some(1e-6));
        assert_eq!(p.run.stop_after_steps, Some(10));
        let q = dem_params(&c, &r, None, 6).unwrap();
        let mut q0 = q.clone();
        q0.snapshot_count = 0;
        assert_eq!(p.key_value(), q0.key_value());
    }

    /// Steps to a depth: the tip starts 3.4 µm above the surface and advances 1 µm per step;
    /// after the first step it is 2.4 µm above. To 10 µm below it needs 12.4 more advances,
    /// i.e. 13 more steps, 14 in all (checked by stepping).
    #[test]
    fn push_steps_to_depth_counts_the_advances() {
        let (v, dt) = (0.02, 5e-5); // 1 µm per step
        let n = push_steps_to_depth(10e-6, -2.4e-6, v, dt).unwrap();
        let mut depth = -3.4e-6;
        let mut steps = 0;
        while depth < 10e-6 - 1e-12 {
            depth += v * dt;
            steps += 1;
        }
        assert_eq!(n, steps);
        assert_eq!(n, 14);
        // A depth already reached: the first step only.
        assert_eq!(push_steps_to_depth(-3e-6, -2.4e-6, v, dt).unwrap(), 1);
        assert!(push_steps_to_depth(1e-3, 0.0, v, 0.0).is_err());
        assert!(push_steps_to_depth(f64::NAN, 0.0, v, dt).is_err());
    }

    /// The study's own figures: 7.4 M steps in 75 h is 36.5 ms per step; at that cost the
    /// extrapolation gives back 75 h and a speed-up of 1.
    #[test]
    fn extrapolation_gives_back_the_study_at_its_own_cost() {
        let per_step = STUDY_WALL_H * 3600.0 / STUDY_STEPS as f64;
        let e = extrapolate(per_step * 1000.0, 1000, 50_000, STUDY_STEPS).unwrap();
        assert!((e.whole_run_wall_h - 75.0).abs() < 1e-9);
        assert!((e.speedup_over_study - 1.0).abs() < 1e-12);
        assert!((e.ns_per_sphere_step - per_step * 1e9 / 50_000.0).abs() < 1e-6);
        assert!(extrapolate(1.0, 0, 10, 10).is_err());
        assert!(extrapolate(f64::NAN, 1, 10, 10).is_err());
    }

    /// Points on the probe axis from z = 0 to 1 (radius 0), surface at 1, zone radius R = 0.2:
    /// with the tip at z_t the awake ones are those above it and those within R below it, a
    /// fraction 1 − z_t + min(R, z_t). Pushed 0.9, its mean over z_t in [0.1, 1] is 0.58 / 0.9.
    #[test]
    fn zone_geometry_of_points_on_the_axis_is_the_analytic_fraction() {
        let n = 100_001;
        let pts: Vec<([f64; 3], f64)> = (0..n)
            .map(|i| ([0.0, 0.0, i as f64 / (n - 1) as f64], 0.0))
            .collect();
        let (r, depth) = (0.2, 0.9);
        let g = zone_geometry(&pts, [0.0, 0.0], 1.0, depth, r, 901).unwrap();
        let frac = |zt: f64| 1.0 - zt + r.min(zt);
        assert!((g.at_start - frac(1.0)).abs() < 1e-4, "{g:?}");
        assert!((g.at_end - frac(0.1)).abs() < 1e-4, "{g:?}");
        // ∫_{0.1}^{1} (1 − z + min(R, z)) dz / 0.9 = (0.405 + 0.18 − ∫_{0.1}^{0.2} (R − z) dz)/0.9
        let exact = (0.405 + 0.18 - 0.005) / 0.9;
        assert!((g.mean - exact).abs() < 1e-4, "{} against {exact}", g.mean);
        // Off the axis by more than R: awake only below the tip, within R of it in 3-D.
        let far = [([0.5, 0.0, 0.5], 0.0)];
        assert_eq!(
            zone_geometry(&far, [0.0, 0.0], 1.0, 0.9, r, 11)
                .unwrap()
                .mean,
            0.0
        );
        assert!(zone_geometry(&[], [0.0, 0.0], 1.0, 0.9, r, 11).is_err());
        // Everything outside the zone asleep at the start: the geometric mean; half of the
        // outside awake: half of the outside all along; all awake: 1.
        let z = ZoneGeometry {
            at_start: 0.2,
            at_end: 0.9,
            mean: 0.6,
        };
        assert_eq!(z.mean_awake(0.2), 0.6);
        assert!((z.mean_awake(0.6) - 0.8).abs() < 1e-12);
        assert_eq!(z.mean_awake(1.0), 1.0);
    }
}
