//! Parameters of the penetration scene, with documented defaults and validation.

use crate::SceneError;
use serde::{Deserialize, Serialize};
use snowpen_dem::DemParams;

/// Parameters of the cone-penetration scene (units in the names): the `[dem]` section.
///
/// Defaults follow the reference study where it states them (σ = 1 MPa, μ = 0.2, damping 0.2,
/// time-step safety 0.5, 60° cone, 20 mm/s) and the DEM's own defaults
/// ([`DemParams::default`], the one place they are written) elsewhere. The DEM knobs that are
/// `Option`s here are unset by default, which means the DEM's default.
///
/// Everything but [`SceneParams::run`] shapes the result and is part of the cache key and the
/// checkpoint key ([`SceneParams::key_value`]). Unknown keys are refused by the driver's
/// configuration reader (serde's `deny_unknown_fields` does not work with the flattened `run`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SceneParams {
    /// Young's modulus E of ice spheres, walls and probe [Pa]. Default 1e9 (a reduced ice
    /// modulus, as DEM studies of snow use; real ice ≈ 9 GPa). Sphere pair kn = E·R₁R₂·2/(R₁+R₂).
    pub young_modulus_pa: f64,
    /// Shear/normal stiffness ratio ks/kn. Default 0.3.
    pub stiffness_ratio: f64,
    /// Ice–ice Coulomb friction coefficient. Default 0.2 (reference study's snow-type runs).
    /// Old name `friction`.
    #[serde(alias = "friction")]
    pub friction_coefficient: f64,
    /// Probe–ice friction coefficient. Default 0.1 (metal on ice, 0.05–0.3). Old name
    /// `probe_friction`.
    #[serde(alias = "probe_friction")]
    pub probe_friction_coefficient: f64,
    /// Wall–ice friction coefficient. Default 0.2. Old name `wall_friction`.
    #[serde(alias = "wall_friction")]
    pub wall_friction_coefficient: f64,
    /// Bond (neck) tensile strength σ [Pa]; each of the N sphere pairs of a bond of area A gets
    /// normal strength σ·A/N [N]. Default 1e6 (reference study).
    pub cohesion_pa: f64,
    /// Shear strength as a multiple of σ (τ = ratio·σ). Default 1.0 (reference study: both σ).
    pub shear_cohesion_ratio: f64,
    /// Cundall damping λ in [0, 1). Default 0.2.
    pub damping: f64,
    /// Time step = safety × critical step. Default 0.5.
    pub time_step_safety: f64,
    /// Gravity acceleration vector `[x, y, z]` [m s⁻²]. Default the DEM's, `[0, 0, −9.81]`.
    /// A single number g (the old scalar `gravity_m_s2`) means `[0, 0, −g]`.
    #[serde(alias = "gravity_m_s2", deserialize_with = "gravity_vector")]
    pub gravity_m_per_s2: [f64; 3],
    /// Probe base (and shaft) radius [m]. `None` (default): min(2.5 mm, ¼ of the sample's
    /// smaller lateral half-width) so side walls stay ≥ 4 probe radii from the axis (gives
    /// 0.625 mm on the reference study's 5 mm sample).
    pub probe_radius_m: Option<f64>,
    /// Full cone apex angle [deg]. Default 60 (SMP).
    pub probe_apex_angle_deg: f64,
    /// Radius of the apex rounding [m]. `None` (default): 1/1000 of the mean sphere radius
    /// (the reference study put a sphere 1000× smaller than the grains at the apex).
    pub probe_apex_radius_m: Option<f64>,
    /// Probe speed [m/s], downwards. Default 0.02 (SMP: 20 mm/s).
    pub probe_speed_m_per_s: f64,
    /// Gap between the tip and the snow surface under the probe at the start of the push [m].
    /// `None` (default): 0.05 × mean sphere radius.
    pub start_gap_m: Option<f64>,
    /// Push depth below the snow surface under the probe ([`crate::surface`]) [m]. `None`
    /// (default): half the (stacked) sample height.
    pub target_depth_m: Option<f64>,
    /// Fixed side walls at the lateral sphere extents. Default true (reference study). Ignored
    /// (no side walls) when `lateral_periodic` is true.
    pub side_walls: bool,
    /// Lateral periodic boundaries (x and y) instead of side walls. Default false. The periods
    /// are the sphere lateral extents of the packing (x_max − x_min, y_max − y_min of the sphere
    /// surfaces) unless `periodic_cell_m` is given; bonds stay as in the packing (none across
    /// the seam), contacts across the seam are frictional.
    pub lateral_periodic: bool,
    /// Periods `[L_x, L_y]` [m] of the lateral periodic cell, overriding the sphere lateral
    /// extent; must be at least that extent (spheres must not overlap their own images).
    /// Default `None`. Only with `lateral_periodic = true`.
    pub periodic_cell_m: Option<[f64; 2]>,
    /// Number of copies of the sample stacked along z (no bonds between copies). Default 1.
    pub stack_copies: u32,
    /// Anchoring at the bottom [m]: clumps with a sphere reaching within this distance of the
    /// bottom (lowest sphere bottom) are held fixed (kinematic, at rest), as if the sample were
    /// frozen to the snow below its cut face. Default 0 (off: the sample rests on the bottom wall).
    pub anchor_bottom_layer_m: f64,
    /// Anchoring at the lateral faces [m]: clumps with a sphere reaching within this distance of
    /// a lateral sphere extent are held fixed, as if the sample continued beyond its cut faces.
    /// Default 0 (off). Refused with `lateral_periodic` (there are no lateral faces).
    pub anchor_side_layer_m: f64,
    /// Settling under gravity before the push [s of simulated time]. Default 0 (off).
    pub settle_time_s: f64,
    /// Spacing of the binned output curve [mm]. Default 0.004134 (SMP).
    pub smp_spacing_mm: f64,
    /// Moving-average window for the force plot [binned samples]. Default 300 (reference study).
    pub moving_average_samples: usize,
    /// VTU snapshots at evenly spaced probe depths, including the start and the end. Default 6;
    /// 0 = none.
    pub snapshot_count: u32,
    /// Steps between two checks of the DEM watchdog (0 = off). Default: the DEM's (100).
    pub watchdog_interval_steps: u64,
    /// DEM active zone: far, resting clumps sleep and a step costs in proportion to the awake
    /// part (see `docs/dem.md`). Default false (measured on 52 k-sphere bonded snow samples at
    /// rest: with the default thresholds 0.79 of the sphere updates and no time saved; with
    /// `sleep_force_n = 1e-6` 5–8× fewer updates but mean-force errors up to 10 %).
    pub active_zone: bool,
    /// Active-zone radius in probe radii (around the probe axis and tip). Default: the DEM's (4).
    pub active_zone_radius_factor: f64,
    /// Active-zone radius [m], overriding `active_zone_radius_factor`. Unset: the DEM's default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub active_zone_radius_m: Option<f64>,
    /// Speed below which a clump may sleep [m/s]. Unset: the DEM's default (1e-3 × the fastest
    /// prescribed speed); 0 = no clump ever sleeps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sleep_speed_m_per_s: Option<f64>,
    /// Net force below which a clump may sleep [N]. Unset: the DEM's default (0.1 × the clump's
    /// weight); 0 = no clump ever sleeps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sleep_force_n: Option<f64>,
    /// Consecutive calm steps before a clump sleeps. Unset: the DEM's default (50).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sleep_steps: Option<u32>,
    /// The active zone's displacement rule [m] instead of the force rule: a clump sleeps when
    /// its unbalanced load and its kinetic energy would move it by at most this against its
    /// contact stiffness, and wakes when its load changes by about this × the stiffness (see
    /// `DemParams::sleep_displacement_m`). Unset (default): the force rule. Exclusive with
    /// `sleep_force_n`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sleep_displacement_m: Option<f64>,
    /// Mass scaling [s]: the clumps whose own bound on the critical step is below this are
    /// made heavier (inertia only, not weight) until it is this. Unset (default): none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_scaling_time_step_s: Option<f64>,
    /// Mass scaling relative to the unscaled critical step at the start (> 1): the target is
    /// this × that step, so the run takes about 1/this of the steps. Exclusive with
    /// `mass_scaling_time_step_s`. Unset (default): none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_scaling_step_factor: Option<f64>,
    /// Verlet skin as a fraction of the mean sphere radius. Unset: the DEM's default (0.2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verlet_skin_fraction: Option<f64>,
    /// Fixed time step [s] instead of `time_step_safety` × the critical step. Unset (default):
    /// the safety rule.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_step_s: Option<f64>,
    /// Speed above which the watchdog stops the run [m/s]. Unset: the DEM's default (100 × the
    /// largest prescribed speed, at least 1 m/s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watchdog_max_speed_m_per_s: Option<f64>,
    /// Yade's anti-ratcheting relative velocity for sphere pairs. Unset: the DEM's default (on).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub avoid_granular_ratcheting: Option<bool>,
    /// A broken bond remembers its reference overlap. Unset: the DEM's default (on).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub broken_bonds_keep_reference_overlap: Option<bool>,
    /// Bending and twisting moments on intact bonds. Unset: the DEM's default (off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub moment_law: Option<bool>,
    /// Rolling stiffness factor αKr (kr = αKr·R1·R2·ks). Unset: the DEM's default (2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rolling_stiffness_factor: Option<f64>,
    /// Twisting stiffness factor αKtw (ktw = αKtw·R1·R2·ks). Unset: the DEM's default (2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub twisting_stiffness_factor: Option<f64>,
    /// How the run is executed, not what it computes: kept out of the cache and checkpoint keys.
    #[serde(flatten)]
    pub run: RunControl,
}

/// Run control of the scene: how a run is executed, never what it computes. The one list of
/// what the cache and checkpoint keys leave out ([`SceneParams::key_value`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunControl {
    /// Wall-clock seconds between checkpoints (0 = never). Default 300.
    pub checkpoint_interval_s: f64,
    /// Stop after this many DEM steps of this call (settling and push together) and return an
    /// unfinished summary (with a checkpoint), as if interrupted. Default `None`. For tests and
    /// time-boxed batches.
    pub stop_after_steps: Option<u64>,
    /// Also checkpoint every this many DEM steps of this call (0 = never). Default 0. Puts the
    /// checkpoints at known steps (the interruption tests; reproducible batch schedules).
    pub checkpoint_interval_steps: u64,
    /// Refuse a run whose estimated wall time exceeds this [h] (see
    /// [`crate::cost`]: steps × spheres × the cost per sphere-step measured over the first
    /// steps). Default 24; `inf` = no limit.
    pub max_estimated_wall_time_h: f64,
}

impl Default for RunControl {
    fn default() -> Self {
        RunControl {
            checkpoint_interval_s: 300.0,
            stop_after_steps: None,
            checkpoint_interval_steps: 0,
            max_estimated_wall_time_h: 24.0,
        }
    }
}

impl Default for SceneParams {
    fn default() -> Self {
        let dem = DemParams::default();
        SceneParams {
            young_modulus_pa: dem.young_modulus_pa,
            stiffness_ratio: dem.stiffness_ratio,
            friction_coefficient: dem.friction_coefficient,
            probe_friction_coefficient: dem.probe_friction_coefficient,
            wall_friction_coefficient: dem.wall_friction_coefficient,
            cohesion_pa: 1e6,
            shear_cohesion_ratio: 1.0,
            damping: dem.damping,
            time_step_safety: dem.time_step_safety,
            gravity_m_per_s2: dem.gravity_m_per_s2,
            probe_radius_m: None,
            probe_apex_angle_deg: 60.0,
            probe_apex_radius_m: None,
            probe_speed_m_per_s: 0.02,
            start_gap_m: None,
            target_depth_m: None,
            side_walls: true,
            lateral_periodic: false,
            periodic_cell_m: None,
            stack_copies: 1,
            anchor_bottom_layer_m: 0.0,
            anchor_side_layer_m: 0.0,
            settle_time_s: 0.0,
            smp_spacing_mm: 0.004134,
            moving_average_samples: 300,
            snapshot_count: 6,
            watchdog_interval_steps: dem.watchdog_interval_steps,
            active_zone: dem.active_zone,
            active_zone_radius_factor: dem.active_zone_radius_factor,
            active_zone_radius_m: None,
            sleep_speed_m_per_s: None,
            sleep_force_n: None,
            sleep_steps: None,
            sleep_displacement_m: None,
            mass_scaling_time_step_s: None,
            mass_scaling_step_factor: None,
            verlet_skin_fraction: None,
            time_step_s: None,
            watchdog_max_speed_m_per_s: None,
            avoid_granular_ratcheting: None,
            broken_bonds_keep_reference_overlap: None,
            moment_law: None,
            rolling_stiffness_factor: None,
            twisting_stiffness_factor: None,
            run: RunControl::default(),
        }
    }
}

/// Deserialises gravity from a vector `[x, y, z]` [m s⁻²], or from one number g, the old
/// scalar form (a magnitude along −z): `[0, 0, −g]`.
fn gravity_vector<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Gravity {
        Vector([f64; 3]),
        Magnitude(f64),
    }
    Ok(match Gravity::deserialize(d)? {
        Gravity::Vector(v) => v,
        Gravity::Magnitude(g) => [0.0, 0.0, -g],
    })
}

/// [`SceneParams`] that passed [`SceneParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidSceneParams {
    pub(crate) p: SceneParams,
    pub(crate) dem: snowpen_dem::ValidDemParams,
}

impl ValidSceneParams {
    /// The checked parameters.
    pub fn get(&self) -> &SceneParams {
        &self.p
    }

    /// The DEM parameters derived from them.
    pub fn dem(&self) -> &snowpen_dem::ValidDemParams {
        &self.dem
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SceneError::Param {
            field,
            message: format!("must be finite and > 0, got {v}"),
        })
    }
}

fn non_negative(field: &'static str, v: f64) -> Result<(), SceneError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SceneError::Param {
            field,
            message: format!("must be finite and ≥ 0, got {v}"),
        })
    }
}

impl SceneParams {
    /// The DEM parameters of this scene: the one place they are derived (unset knobs keep the
    /// DEM's defaults).
    pub fn dem_params(&self) -> DemParams {
        let d = DemParams::default();
        DemParams {
            young_modulus_pa: self.young_modulus_pa,
            stiffness_ratio: self.stiffness_ratio,
            friction_coefficient: self.friction_coefficient,
            probe_friction_coefficient: self.probe_friction_coefficient,
            wall_friction_coefficient: self.wall_friction_coefficient,
            damping: self.damping,
            gravity_m_per_s2: self.gravity_m_per_s2,
            time_step_safety: self.time_step_safety,
            time_step_s: self.time_step_s.or(d.time_step_s),
            verlet_skin_fraction: self.verlet_skin_fraction.unwrap_or(d.verlet_skin_fraction),
            watchdog_interval_steps: self.watchdog_interval_steps,
            watchdog_max_speed_m_per_s: self
                .watchdog_max_speed_m_per_s
                .or(d.watchdog_max_speed_m_per_s),
            avoid_granular_ratcheting: self
                .avoid_granular_ratcheting
                .unwrap_or(d.avoid_granular_ratcheting),
            broken_bonds_keep_reference_overlap: self
                .broken_bonds_keep_reference_overlap
                .unwrap_or(d.broken_bonds_keep_reference_overlap),
            moment_law: self.moment_law.unwrap_or(d.moment_law),
            rolling_stiffness_factor: self
                .rolling_stiffness_factor
                .unwrap_or(d.rolling_stiffness_factor),
            twisting_stiffness_factor: self
                .twisting_stiffness_factor
                .unwrap_or(d.twisting_stiffness_factor),
            active_zone: self.active_zone,
            active_zone_radius_m: self.active_zone_radius_m.or(d.active_zone_radius_m),
            active_zone_radius_factor: self.active_zone_radius_factor,
            sleep_speed_m_per_s: self.sleep_speed_m_per_s.or(d.sleep_speed_m_per_s),
            sleep_force_n: self.sleep_force_n.or(d.sleep_force_n),
            sleep_steps: self.sleep_steps.unwrap_or(d.sleep_steps),
            sleep_displacement_m: self.sleep_displacement_m.or(d.sleep_displacement_m),
            mass_scaling_time_step_s: self.mass_scaling_time_step_s.or(d.mass_scaling_time_step_s),
            mass_scaling_step_factor: self.mass_scaling_step_factor.or(d.mass_scaling_step_factor),
            allow_unstable_time_step: d.allow_unstable_time_step,
        }
    }

    /// The parameters that shape the result, as JSON: all but [`SceneParams::run`]. Keys of the
    /// dem stage's cache entries and of the run's checkpoints.
    pub fn key_value(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        let run = serde_json::to_value(&self.run).unwrap_or(serde_json::Value::Null);
        if let (Some(m), Some(r)) = (v.as_object_mut(), run.as_object()) {
            for k in r.keys() {
                m.remove(k);
            }
        }
        v
    }

    /// Checks every field; the error names the field and the allowed range.
    pub fn check(&self) -> Result<ValidSceneParams, SceneError> {
        positive("young_modulus_pa", self.young_modulus_pa)?;
        non_negative("cohesion_pa", self.cohesion_pa)?;
        non_negative("shear_cohesion_ratio", self.shear_cohesion_ratio)?;
        positive("probe_speed_m_per_s", self.probe_speed_m_per_s)?;
        positive("smp_spacing_mm", self.smp_spacing_mm)?;
        non_negative("settle_time_s", self.settle_time_s)?;
        non_negative("anchor_bottom_layer_m", self.anchor_bottom_layer_m)?;
        non_negative("anchor_side_layer_m", self.anchor_side_layer_m)?;
        if self.lateral_periodic && self.anchor_side_layer_m > 0.0 {
            return Err(SceneError::Param {
                field: "anchor_side_layer_m",
                message: "a periodic sample has no lateral faces to anchor; set it to 0 or turn lateral_periodic off".into(),
            });
        }
        non_negative("checkpoint_interval_s", self.run.checkpoint_interval_s)?;
        if self.run.max_estimated_wall_time_h.is_nan() || self.run.max_estimated_wall_time_h <= 0.0
        {
            return Err(SceneError::Param {
                field: "max_estimated_wall_time_h",
                message: format!(
                    "must be > 0 (inf = no limit), got {}",
                    self.run.max_estimated_wall_time_h
                ),
            });
        }
        if let Some(r) = self.probe_radius_m {
            positive("probe_radius_m", r)?;
        }
        if let Some(r) = self.probe_apex_radius_m {
            non_negative("probe_apex_radius_m", r)?;
        }
        if let Some(g) = self.start_gap_m {
            non_negative("start_gap_m", g)?;
        }
        if let Some(d) = self.target_depth_m {
            positive("target_depth_m", d)?;
        }
        if !(self.probe_apex_angle_deg > 0.0 && self.probe_apex_angle_deg < 180.0) {
            return Err(SceneError::Param {
                field: "probe_apex_angle_deg",
                message: format!("must lie in (0, 180), got {}", self.probe_apex_angle_deg),
            });
        }
        if self.stack_copies == 0 {
            return Err(SceneError::Param {
                field: "stack_copies",
                message: "must be ≥ 1".into(),
            });
        }
        if let Some(cell) = self.periodic_cell_m {
            if !self.lateral_periodic {
                return Err(SceneError::Param {
                    field: "periodic_cell_m",
                    message: "is set but lateral_periodic is false; set lateral_periodic = true or remove periodic_cell_m".into(),
                });
            }
            positive("periodic_cell_m", cell[0])?;
            positive("periodic_cell_m", cell[1])?;
        }
        let dem = self.dem_params().check()?;
        Ok(ValidSceneParams {
            p: self.clone(),
            dem,
        })
    }
}
