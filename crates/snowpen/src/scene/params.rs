//! Parameters of the penetration scene, with documented defaults and validation.

use super::SceneError;
use serde::{Deserialize, Serialize};
use snowpen_dem::DemParams;

/// Parameters of the cone-penetration scene (units in the names).
///
/// Defaults follow the reference study where it states them (σ = 1 MPa, μ = 0.2, damping 0.2,
/// time-step safety 0.5, 60° cone, 20 mm/s) and Yade/DEM defaults elsewhere.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneParams {
    /// Young's modulus E of ice spheres, walls and probe [Pa]. Default 1e9 (a reduced ice
    /// modulus, as DEM studies of snow use; real ice ≈ 9 GPa). Sphere pair kn = E·R₁R₂·2/(R₁+R₂).
    pub young_modulus_pa: f64,
    /// Shear/normal stiffness ratio ks/kn. Default 0.3.
    pub stiffness_ratio: f64,
    /// Ice–ice Coulomb friction coefficient. Default 0.2 (reference study's snow-type runs).
    pub friction: f64,
    /// Probe–ice friction coefficient. Default 0.1 (metal on ice, 0.05–0.3).
    pub probe_friction: f64,
    /// Wall–ice friction coefficient. Default 0.2.
    pub wall_friction: f64,
    /// Bond (neck) tensile strength σ [Pa]; each of the N sphere pairs of a bond of area A gets
    /// normal strength σ·A/N [N]. Default 1e6 (reference study).
    pub cohesion_pa: f64,
    /// Shear strength as a multiple of σ (τ = ratio·σ). Default 1.0 (reference study: both σ).
    pub shear_cohesion_ratio: f64,
    /// Cundall damping λ in [0, 1). Default 0.2.
    pub damping: f64,
    /// Time step = safety × critical step. Default 0.5.
    pub time_step_safety: f64,
    /// Gravity magnitude [m s⁻²] (acts along −z). Default 9.81.
    pub gravity_m_s2: f64,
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
    /// Gap between the tip and the sample top at the start of the push [m]. `None` (default):
    /// 0.05 × mean sphere radius.
    pub start_gap_m: Option<f64>,
    /// Push depth below the sample top (highest sphere top) [m]. `None` (default): half the
    /// (stacked) sample height.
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
    /// Wall-clock seconds between checkpoints (0 = never). Default 300.
    pub checkpoint_interval_s: f64,
    /// Steps between two checks of the DEM watchdog (0 = off). Default 100.
    pub watchdog_interval_steps: u64,
    /// Stop after this many DEM steps of this call (settling and push together) and return an
    /// unfinished summary (with a checkpoint), as if interrupted. Default `None`. For tests and
    /// time-boxed batches.
    pub stop_after_steps: Option<u64>,
    /// DEM active zone: far, resting clumps sleep (see `docs/dem.md`). Default false (measured:
    /// no speed-up on the bonded-bed benchmark, probe-force error up to 5–14 % of the mean).
    pub active_zone: bool,
    /// Active-zone radius in probe radii (around the probe axis and tip). Default 4.
    pub active_zone_radius_factor: f64,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            young_modulus_pa: 1e9,
            stiffness_ratio: 0.3,
            friction: 0.2,
            probe_friction: 0.1,
            wall_friction: 0.2,
            cohesion_pa: 1e6,
            shear_cohesion_ratio: 1.0,
            damping: 0.2,
            time_step_safety: 0.5,
            gravity_m_s2: 9.81,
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
            checkpoint_interval_s: 300.0,
            watchdog_interval_steps: 100,
            stop_after_steps: None,
            active_zone: false,
            active_zone_radius_factor: 4.0,
        }
    }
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
    /// The DEM parameters of this scene.
    pub fn dem_params(&self) -> DemParams {
        DemParams {
            young_modulus_pa: self.young_modulus_pa,
            stiffness_ratio: self.stiffness_ratio,
            friction_coefficient: self.friction,
            probe_friction_coefficient: self.probe_friction,
            wall_friction_coefficient: self.wall_friction,
            damping: self.damping,
            gravity_m_s2: [0.0, 0.0, -self.gravity_m_s2],
            time_step_safety: self.time_step_safety,
            watchdog_interval_steps: self.watchdog_interval_steps,
            active_zone: self.active_zone,
            active_zone_radius_factor: self.active_zone_radius_factor,
            ..DemParams::default()
        }
    }

    /// Checks every field; the error names the field and the allowed range.
    pub fn check(&self) -> Result<ValidSceneParams, SceneError> {
        positive("young_modulus_pa", self.young_modulus_pa)?;
        non_negative("cohesion_pa", self.cohesion_pa)?;
        non_negative("shear_cohesion_ratio", self.shear_cohesion_ratio)?;
        non_negative("gravity_m_s2", self.gravity_m_s2)?;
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
        non_negative("checkpoint_interval_s", self.checkpoint_interval_s)?;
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
