//! Material, contact and numerical parameters of a DEM run, and their validation.

use serde::{Deserialize, Serialize};

use crate::error::DemError;

/// Parameters of the contact law, the integrator and the numerics.
///
/// Every field has a documented default ([`DemParams::default`]); units are in the names.
/// Validate with [`DemParams::check`] before use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemParams {
    /// Young's modulus E of the spheres, walls and probe [Pa] (default 1e9). Normal stiffness
    /// of a sphere pair is kn = 2·E·R1·E·R2/(E·R1 + E·R2); of a sphere on a wall or the probe
    /// kn = E·R (Yade's box/wall convention, radius1 = radius2 = R).
    pub young_modulus_pa: f64,
    /// Shear to normal stiffness ratio ks/kn (Yade's CohFrictMat `poisson`) (default 0.3).
    pub stiffness_ratio: f64,
    /// Sphere–sphere Coulomb friction coefficient tan φ (default 0.2).
    pub friction_coefficient: f64,
    /// Sphere–probe Coulomb friction coefficient (default 0.1).
    pub probe_friction_coefficient: f64,
    /// Sphere–wall Coulomb friction coefficient (default 0.2).
    pub wall_friction_coefficient: f64,
    /// Cundall non-viscous damping λ in [0, 1) (default 0.2, Yade's NewtonIntegrator default).
    pub damping: f64,
    /// Gravity acceleration vector [m s⁻²] (default [0, 0, −9.81]).
    #[serde(alias = "gravity_m_s2")]
    pub gravity_m_per_s2: [f64; 3],
    /// Time step as a fraction of the critical step (default 0.5). Used when `time_step_s` is None.
    pub time_step_safety: f64,
    /// Fixed time step [s]; None (default) → `time_step_safety` × critical step at start.
    pub time_step_s: Option<f64>,
    /// Allow a time step above the stability limit (default false: refuse to start). Only for
    /// tests that demonstrate the instability and the watchdog.
    pub allow_unstable_time_step: bool,
    /// Verlet skin as a fraction of the mean sphere radius (default 0.2). Candidate pairs are those
    /// within (R1 + R2 + skin); the lists are rebuilt when a sphere moved more than skin/2.
    pub verlet_skin_fraction: f64,
    /// Steps between two watchdog checks (default 100; 0 disables the watchdog).
    pub watchdog_interval_steps: u64,
    /// Speed above which the watchdog stops the run [m s⁻¹]; None (default) → 100 × the largest
    /// prescribed speed (probe, walls, kinematic clumps), at least 1 m s⁻¹.
    #[serde(alias = "watchdog_max_speed_m_s")]
    pub watchdog_max_speed_m_per_s: Option<f64>,
    /// Use Yade's anti-ratcheting relative velocity (α = (R1+R2)/(R1+R2−u_n)) for sphere pairs
    /// (default true, Yade's `avoidGranularRatcheting`).
    pub avoid_granular_ratcheting: bool,
    /// A broken or separated bond remembers its reference overlap max(u_n^p, 0), so re-contact
    /// pushes only beyond the bonded state (default true; false = strict Yade 2019, where a bond
    /// created with an overlap repels with kn·u_n right after breaking).
    pub broken_bonds_keep_reference_overlap: bool,
    /// Bending and twisting moments on intact bonds (Yade `momentRotationLaw`, incremental form,
    /// elastic: no plastic caps) (default false, as in Yade).
    pub moment_law: bool,
    /// αKr: rolling stiffness kr = αKr·R1·R2·ks (default 2.0, Yade's CohFrictMat default).
    pub rolling_stiffness_factor: f64,
    /// αKtw: twisting stiffness ktw = αKtw·R1·R2·ks (default 2.0).
    pub twisting_stiffness_factor: f64,
    /// Active zone: stop integrating dynamic clumps that are far from the probe and at rest, and
    /// stop re-evaluating contacts between two such sleeping clumps (or a sleeping clump and a
    /// fixed wall), whose forces stay frozen (default false; see `docs/dem.md`). A clump falls
    /// asleep when, for `sleep_steps` consecutive steps, it is farther than
    /// `active_zone_radius_m` from the probe, its fastest member point moves slower than
    /// `sleep_speed_m_per_s`, and its net force (contacts + gravity) is below the force threshold
    /// (torque below threshold × clump extent). It wakes when its net force or torque exceeds
    /// twice the threshold (a contact with an awake body changed) or the probe comes within
    /// the radius. Off → bit-identical to the model without the option.
    pub active_zone: bool,
    /// Radius of the active zone around the probe (axis above the tip, and the tip) [m];
    /// measured from the clump's bounding sphere. None (default) → `active_zone_radius_factor`
    /// × the probe base radius.
    pub active_zone_radius_m: Option<f64>,
    /// Active-zone radius in probe base radii, used when `active_zone_radius_m` is None
    /// (default 4).
    pub active_zone_radius_factor: f64,
    /// Speed below which a clump may sleep [m s⁻¹] (|v| + |ω|·extent). None (default) → 1e-3 ×
    /// the fastest prescribed speed (probe, walls, kinematic clumps), or 1e-6 m/s if nothing moves.
    /// 0 → no clump ever sleeps (the full model, bit for bit).
    #[serde(alias = "sleep_speed_m_s")]
    pub sleep_speed_m_per_s: Option<f64>,
    /// Net force (contacts + gravity) below which a clump may sleep [N]. None (default) →
    /// 0.1 × the clump's weight. 0 → no clump ever sleeps.
    pub sleep_force_n: Option<f64>,
    /// Consecutive calm steps before a clump sleeps (default 50).
    pub sleep_steps: u32,
    /// Active zone, displacement rule [m]: None (default) → the force rule above
    /// (`sleep_force_n`). Some(δ) → a clump's load and motion are measured as lengths against
    /// its bond stiffness k (the sum of the normal stiffnesses of its intact bonds; frictional
    /// contacts do not count, since a clump they alone hold can slide or roll under a tiny load,
    /// so such a clump sleeps only exactly at rest and unloaded). It is calm when its vibration amplitude A, with A² = (|F|² +
    /// |T|²/ext²)/k² + 2·E_kin/k (F, T: net force and torque, ext: clump extent, E_kin: kinetic
    /// energy), is at most δ: its unbalanced load and its motion would move it by at most δ. A is
    /// conserved along an undamped oscillation about the clump's equilibrium, so the decision
    /// does not depend on the time step or on mass scaling. A sleeper wakes when its load alone
    /// exceeds 2δ (|F|² + |T|²/ext² > (2δ·k)²): its neighbours' surfaces moved by about δ or
    /// more. `sleep_speed_m_per_s` applies on top only when it is set. Exclusive with
    /// `sleep_force_n`.
    pub sleep_displacement_m: Option<f64>,
    /// Mass scaling [s]: at the start, the mass and inertia of each dynamic clump whose own
    /// bound on the critical step is below this are multiplied by the factor that lifts it to
    /// this, so that the critical step is at least this (until new contacts lower it). Gravity
    /// still acts on the true mass. Changes the dynamics of the scaled clumps: measure its
    /// error (docs/penetration.md). None (default) → no scaling.
    pub mass_scaling_time_step_s: Option<f64>,
    /// Mass scaling relative to the unscaled critical step (dimensionless, > 1): the target of
    /// `mass_scaling_time_step_s` is this × the critical step of the unscaled state at the
    /// start, so the step (at the same safety) is this many times longer. Exclusive with
    /// `mass_scaling_time_step_s`. None (default) → no mass scaling.
    pub mass_scaling_step_factor: Option<f64>,
}

impl Default for DemParams {
    fn default() -> Self {
        Self {
            young_modulus_pa: 1e9,
            stiffness_ratio: 0.3,
            friction_coefficient: 0.2,
            probe_friction_coefficient: 0.1,
            wall_friction_coefficient: 0.2,
            damping: 0.2,
            gravity_m_per_s2: [0.0, 0.0, -9.81],
            time_step_safety: 0.5,
            time_step_s: None,
            allow_unstable_time_step: false,
            verlet_skin_fraction: 0.2,
            watchdog_interval_steps: 100,
            watchdog_max_speed_m_per_s: None,
            avoid_granular_ratcheting: true,
            broken_bonds_keep_reference_overlap: true,
            moment_law: false,
            rolling_stiffness_factor: 2.0,
            twisting_stiffness_factor: 2.0,
            active_zone: false,
            active_zone_radius_m: None,
            active_zone_radius_factor: 4.0,
            sleep_speed_m_per_s: None,
            sleep_force_n: None,
            sleep_steps: 50,
            sleep_displacement_m: None,
            mass_scaling_time_step_s: None,
            mass_scaling_step_factor: None,
        }
    }
}

/// Parameters that passed [`DemParams::check`]. Not `Deserialize`: the only way to one is
/// `check()`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ValidDemParams(DemParams);

impl ValidDemParams {
    /// The validated parameters.
    pub fn get(&self) -> &DemParams {
        &self.0
    }
}

impl std::ops::Deref for ValidDemParams {
    type Target = DemParams;
    fn deref(&self) -> &DemParams {
        &self.0
    }
}

fn bad(field: &'static str, expected: &'static str, found: f64) -> DemError {
    DemError::InvalidParameter {
        field,
        expected,
        found: format!("{found}"),
    }
}

impl DemParams {
    /// Validate every field; the error names the field, what was expected and what was found.
    pub fn check(&self) -> Result<ValidDemParams, DemError> {
        let p = self;
        if !(p.young_modulus_pa.is_finite() && p.young_modulus_pa > 0.0) {
            return Err(bad(
                "young_modulus_pa",
                "finite and > 0",
                p.young_modulus_pa,
            ));
        }
        if !(p.stiffness_ratio.is_finite() && p.stiffness_ratio >= 0.0) {
            return Err(bad("stiffness_ratio", "finite and >= 0", p.stiffness_ratio));
        }
        for (name, v) in [
            ("friction_coefficient", p.friction_coefficient),
            ("probe_friction_coefficient", p.probe_friction_coefficient),
            ("wall_friction_coefficient", p.wall_friction_coefficient),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(name, "finite and >= 0", v));
            }
        }
        if !(p.damping.is_finite() && (0.0..1.0).contains(&p.damping)) {
            return Err(bad("damping", "in [0, 1)", p.damping));
        }
        for g in p.gravity_m_per_s2 {
            if !g.is_finite() {
                return Err(bad("gravity_m_per_s2", "finite components", g));
            }
        }
        if !(p.time_step_safety.is_finite() && p.time_step_safety > 0.0) {
            return Err(bad(
                "time_step_safety",
                "finite and > 0",
                p.time_step_safety,
            ));
        }
        if p.time_step_safety > 1.0 && !p.allow_unstable_time_step {
            return Err(bad(
                "time_step_safety",
                "<= 1 (above 1 the step exceeds the stability limit; set allow_unstable_time_step to force it)",
                p.time_step_safety,
            ));
        }
        if let Some(dt) = p.time_step_s {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(bad("time_step_s", "finite and > 0", dt));
            }
        }
        if !(p.verlet_skin_fraction.is_finite() && p.verlet_skin_fraction > 0.0) {
            return Err(bad(
                "verlet_skin_fraction",
                "finite and > 0",
                p.verlet_skin_fraction,
            ));
        }
        for (name, v) in [
            ("rolling_stiffness_factor", p.rolling_stiffness_factor),
            ("twisting_stiffness_factor", p.twisting_stiffness_factor),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(name, "finite and >= 0", v));
            }
        }
        if let Some(v) = p.mass_scaling_time_step_s {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad("mass_scaling_time_step_s", "finite and > 0", v));
            }
        }
        if let Some(v) = p.mass_scaling_step_factor {
            if !(v.is_finite() && v > 1.0) {
                return Err(bad(
                    "mass_scaling_step_factor",
                    "finite and > 1 (the scaled critical step over the unscaled one)",
                    v,
                ));
            }
            if let Some(t) = p.mass_scaling_time_step_s {
                return Err(bad(
                    "mass_scaling_step_factor",
                    "unset when mass_scaling_time_step_s is set (give the target one way)",
                    t,
                ));
            }
        }
        if let Some(v) = p.watchdog_max_speed_m_per_s {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad("watchdog_max_speed_m_per_s", "finite and > 0", v));
            }
        }
        for (name, v) in [
            ("active_zone_radius_m", p.active_zone_radius_m),
            ("sleep_speed_m_per_s", p.sleep_speed_m_per_s),
            ("sleep_force_n", p.sleep_force_n),
            ("sleep_displacement_m", p.sleep_displacement_m),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(name, "finite and >= 0", v));
                }
            }
        }
        if !(p.active_zone_radius_factor.is_finite() && p.active_zone_radius_factor >= 0.0) {
            return Err(bad(
                "active_zone_radius_factor",
                "finite and >= 0",
                p.active_zone_radius_factor,
            ));
        }
        if let (Some(_), Some(f)) = (p.sleep_displacement_m, p.sleep_force_n) {
            return Err(bad(
                "sleep_force_n",
                "unset when sleep_displacement_m is set (one sleep rule: force or displacement)",
                f,
            ));
        }
        if p.sleep_steps == 0 {
            return Err(bad("sleep_steps", ">= 1", 0.0));
        }
        Ok(ValidDemParams(p.clone()))
    }
}
