//! The cost guard of a penetration run: how many steps, sphere-steps, how much memory and how
//! much wall time a run will take, and the refusal of a run whose estimate exceeds the limit
//! (`[dem] max_estimated_wall_time_h`, default 24 h).
//!
//! How the wall time is estimated: the steps of the run are known before it starts
//! (settling: ⌈settle_time_s / Δt⌉; push: ⌈(target_depth_m + start_gap_m) / (v·Δt)⌉, Δt fixed for
//! the run). The cost of one sphere-step is measured on this machine over the run's own first
//! steps after the first (which builds the first contact lists) — at least
//! [`CALIBRATION_MIN_STEPS`] steps and [`CALIBRATION_MIN_S`] of wall time (these steps are part
//! of the run, not extra work) — as wall time / (steps × spheres), and
//! multiplied by the sphere-steps left. The memory is the process's resident set at that moment
//! (every per-sphere array of the DEM is allocated by then; the contact list grows with the
//! number of touching pairs only).

use serde::{Deserialize, Serialize};

/// Steps the calibration takes at least.
pub const CALIBRATION_MIN_STEPS: u64 = 3;
/// Wall time the calibration takes at least [s] (unless the run ends sooner).
pub const CALIBRATION_MIN_S: f64 = 0.5;

/// What a run will cost, before it starts and after the calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CostEstimate {
    /// DEM steps of the whole run (settling and push).
    pub steps: u64,
    /// Steps still to do when this call started (less than `steps` when resuming).
    pub steps_left: u64,
    /// Spheres of the scene.
    pub spheres: usize,
    /// Sphere-steps left: `steps_left × spheres`.
    pub sphere_steps_left: f64,
    /// Steps the cost was measured over (0: not measured yet).
    pub calibration_steps: u64,
    /// Wall time of those steps [s].
    pub calibration_wall_s: f64,
    /// Measured wall time per sphere-step [ns] (None before the calibration).
    pub ns_per_sphere_step: Option<f64>,
    /// Estimated wall time of the steps left [s] (None before the calibration).
    pub estimated_wall_time_s: Option<f64>,
    /// Resident memory of the process when the estimate was made [bytes] (None where
    /// `/proc/self/status` does not exist).
    pub resident_memory_bytes: Option<u64>,
}

impl CostEstimate {
    /// The estimate before any step: counts and memory, no timing yet.
    pub fn before(steps: u64, steps_left: u64, spheres: usize) -> Self {
        CostEstimate {
            steps,
            steps_left,
            spheres,
            sphere_steps_left: steps_left as f64 * spheres as f64,
            calibration_steps: 0,
            calibration_wall_s: 0.0,
            ns_per_sphere_step: None,
            estimated_wall_time_s: None,
            resident_memory_bytes: resident_memory_bytes(),
        }
    }

    /// The estimate once `calibration_steps` steps took `wall_s` seconds.
    pub fn measured(&self, calibration_steps: u64, wall_s: f64) -> Self {
        let ns = wall_s * 1e9 / (calibration_steps.max(1) as f64 * self.spheres.max(1) as f64);
        CostEstimate {
            calibration_steps,
            calibration_wall_s: wall_s,
            ns_per_sphere_step: Some(ns),
            estimated_wall_time_s: Some(ns * 1e-9 * self.sphere_steps_left),
            resident_memory_bytes: resident_memory_bytes(),
            ..self.clone()
        }
    }

    /// One line for the user: steps, spheres, sphere-steps, memory and (once measured) the
    /// cost per sphere-step and the wall time.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "DEM cost: {} steps ({} left) × {} spheres = {:.3e} sphere-steps left",
            self.steps, self.steps_left, self.spheres, self.sphere_steps_left
        );
        if let Some(m) = self.resident_memory_bytes {
            s += &format!(", resident memory {:.1} MiB", m as f64 / 1048576.0);
        }
        match (self.ns_per_sphere_step, self.estimated_wall_time_s) {
            (Some(ns), Some(w)) => {
                s += &format!(
                    "; {ns:.0} ns per sphere-step measured over the first {} steps ({:.2} s) → estimated wall time {}",
                    self.calibration_steps,
                    self.calibration_wall_s,
                    human_duration(w)
                );
            }
            _ => s += "; measuring the cost per sphere-step over the first steps",
        }
        s
    }
}

/// `3.2 s`, `4.5 min`, `7.1 h`, `12.0 days`, `3.4 years`.
pub fn human_duration(s: f64) -> String {
    if !s.is_finite() {
        format!("{s} s")
    } else if s < 60.0 {
        format!("{s:.1} s")
    } else if s < 3600.0 {
        format!("{:.1} min", s / 60.0)
    } else if s < 86400.0 * 2.0 {
        format!("{:.1} h", s / 3600.0)
    } else if s < 86400.0 * 365.0 {
        format!("{:.1} days", s / 86400.0)
    } else {
        format!("{:.1} years", s / (86400.0 * 365.25))
    }
}

/// The process's resident memory [bytes] (`VmRSS` of `/proc/self/status`).
pub fn resident_memory_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measured_cost_scales_with_the_sphere_steps_left() {
        let e = CostEstimate::before(1000, 800, 50);
        assert_eq!(e.sphere_steps_left, 40_000.0);
        // 10 steps of 50 spheres in 1 ms: 2000 ns per sphere-step; 40 000 left → 0.08 s.
        let m = e.measured(10, 1e-3);
        assert!((m.ns_per_sphere_step.unwrap() - 2000.0).abs() < 1e-9);
        assert!((m.estimated_wall_time_s.unwrap() - 0.08).abs() < 1e-12);
        assert!(
            m.describe().contains("estimated wall time 0.1 s"),
            "{}",
            m.describe()
        );
        assert_eq!(human_duration(7200.0), "2.0 h");
        assert_eq!(human_duration(86400.0 * 10.0), "10.0 days");
    }
}
