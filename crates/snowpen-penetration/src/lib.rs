//! The cone-penetration DEM scene of snowpen: assembly from a packing, the push, and its
//! outputs. The `dem` stage and the `penetrate` command run it through [`run_penetration`]`(&Packing,
//! &ValidSceneParams, out_dir, progress)`; studies drive the same [`Push`] with observers of
//! their own.
//!
//! - [`params`]: the `[dem]` parameters (one name and one default each; run control apart);
//! - [`assemble`](mod@assemble): packing → DEM [`State`](snowpen_dem::State) (clumps, bonds,
//!   walls, probe);
//! - [`push`]: the one push driver (settling, then the push) and its observer interface;
//! - [`run`]: the run with files (force log, snapshots, checkpoints, progress, outputs);
//! - [`checkpoint`]: resumable checkpoints; [`forcelog`]: the per-step force log;
//! - [`cost`]: the cost estimate printed before a run and the refusal above the limit;
//! - [`analysis`]: analysis and plots of a run (grain displacement vs radial distance, broken
//!   bonds vs depth, force–depth, slice views);
//! - [`surface`]: the snow surface under the probe, depth 0 of the push.
//!
//! # Scene rules
//! - One rigid clump per packing clump (mass, centre of mass and principal inertia from the
//!   packing, i.e. from the voxels); member spheres from the packing.
//! - Bonds: every sphere pair of a packing bond of area A with N pairs gets normal strength
//!   σ·A/N and shear strength ratio·σ·A/N; bonded contacts start force-free (the DEM sets
//!   u_n^p = current overlap); every other touching pair is frictional only.
//! - A fixed bottom wall at the lowest sphere bottom; fixed side walls at the lateral sphere
//!   extents (optional); free top. Or `lateral_periodic`: a periodic cell along x and y
//!   (`snowpen_dem::PeriodicCell`, periods = the sphere lateral extent or `periodic_cell_m`,
//!   origin at the lower extent), no side walls, bonds as in the packing, contacts across the
//!   seam frictional; radial distances from the probe axis use the minimum image.
//!   `stack_copies` stacks copies of the sample along z (offset by the sphere extent height —
//!   the packing does not carry the volume size; no bonds across copies).
//! - Probe: cone (apex angle 60° by default) + cylindrical shaft of the same radius + rounded
//!   apex, axis vertical through the lateral centre, moving down at `probe_speed_m_per_s`.
//!   Depth 0 is the snow surface under the probe: the tip height at which the descending probe
//!   would first touch a sphere ([`surface`]), as an SMP measures depth from the snow surface at
//!   the probe. The tip starts `start_gap_m` above it and stops `target_depth_m` below it. The
//!   sample top (the highest sphere top anywhere) is reported beside it. Optional settling under
//!   gravity first (probe at rest; the surface is then found again on the settled sample);
//!   settling is checkpointed and resumes bit for bit like the push.
//!
//! # Outputs (in `out_dir`)
//! `probe_force.bin` (every step, [`forcelog`]), `probe_force_binned.csv` (`distance_mm,force_N`,
//! depth below the surface under the probe, F_z binned to the SMP spacing), `broken_bonds.csv`,
//! `grain_displacement.csv`, plots `penetration_{force,broken_bonds,displacement,slice}.{png,svg}`,
//! VTU snapshots + `penetration.pvd`, `penetration_summary.json`; `checkpoint/` while running.
#![allow(clippy::too_many_arguments)]

pub mod analysis;
pub mod assemble;
pub mod checkpoint;
pub mod cost;
pub mod forcelog;
pub mod params;
pub mod push;
pub mod run;
pub mod surface;
#[cfg(test)]
mod tests;

pub use assemble::{assemble, Scene};
pub use cost::CostEstimate;
pub use params::{RunControl, SceneParams, ValidSceneParams};
pub use push::{Pause, Push, PushObserver, PushProgress, TimeStepChangeReport, TimeStepLimit};
pub use run::{run_penetration, PenetrationSummary, ZoneReport};

/// Version of the scene's outputs (part of the DEM stage's cache key; bump when outputs change).
/// 2: depth 0 and the start of the push at the surface under the probe, not the sample top.
/// 3: `friction`, `probe_friction`, `wall_friction` renamed `*_coefficient` and gravity a
///    vector `gravity_m_per_s2` (the names are in the key; outputs unchanged).
pub const SCENE_VERSION: u32 = 3;

/// Errors of the penetration scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A scene parameter is out of range.
    #[error("invalid scene parameter {field}: {message}")]
    Param {
        /// Parameter name (with unit).
        field: &'static str,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The packing cannot be turned into a scene.
    #[error("packing: {0}")]
    Packing(String),
    /// The DEM refused the scene or stopped the run.
    #[error(transparent)]
    Dem(#[from] snowpen_dem::DemError),
    /// Binning or writing the force profile failed.
    #[error(transparent)]
    Smp(#[from] snowpen_smp::SmpError),
    /// Drawing a plot or writing a VTK snapshot failed.
    #[error(transparent)]
    Viz(#[from] snowpen_viz::VizError),
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// File concerned.
        path: std::path::PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A force log is malformed.
    #[error("force log {0}")]
    ForceLog(String),
    /// A checkpoint could not be used.
    #[error("resume: {0}")]
    Resume(String),
    /// The run's estimated wall time exceeds `[dem] max_estimated_wall_time_h`.
    #[error("{0}")]
    CostLimit(String),
}

/// The [`SceneError::Io`] of a file operation on `path`.
pub(crate) fn io(path: &std::path::Path, e: std::io::Error) -> SceneError {
    SceneError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}
