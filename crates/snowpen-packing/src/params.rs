//! Parameters of the packing stage: [`PackingParams`] → [`PackingParams::check`] → [`ValidPackingParams`].

use crate::PackingError;
use serde::{Deserialize, Serialize};

/// How the deletion rate D thins the medial spheres (see the crate docs for the exact rules).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DeletionRule {
    /// Nested farthest-first thinning (default): a D-independent greedy order gives every sphere
    /// an insertion level λ; the spheres kept at rate D are exactly those with λ > D. Monotone by
    /// construction: a larger D (or R_min) keeps a subset.
    Nested,
    /// The literal sweep of science.md §3.2: by decreasing radius, keep sphere i and delete every
    /// not-yet-kept j with |c_j − c_i| < D·r_i. Not monotone in D in general (see the docs);
    /// kept for comparison.
    RadiusSweep,
    /// Volume-aware: the medial balls ≥ R_min are ordered by lazy greedy marginal coverage of
    /// the grain's voxels (ties: larger radius first); rate D deletes the last fraction D of that
    /// order (keeps the first ⌈(1 − D)·n⌉, at least one). D = 0 keeps all; the kept set is nested
    /// in D, and its size is non-increasing in D and in R_min (default: best accuracy per sphere).
    #[default]
    Coverage,
}

/// How the union of a grain's spheres is made connected after thinning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ConnectMode {
    /// Re-insert the shortest chains of deleted medial balls (≥ R_min first) joining the
    /// largest ball's component to the others (default).
    #[default]
    Bridge,
    /// Keep only the component of the largest ball (drops detached balls). With the nested rule
    /// this keeps the result exactly nested in D and R_min.
    DropDetached,
    /// Leave the union as thinned (may be disconnected; reported).
    Off,
}

/// User parameters of the packing stage. Every field has a documented default ([`Default`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PackingParams {
    /// Deletion rate D ∈ [0, 1] (dimensionless). 0 keeps every medial sphere; larger values
    /// delete more; its exact meaning depends on [`PackingParams::rule`]. Default **0.75**.
    /// Old name `d`.
    #[serde(alias = "d")]
    pub deletion_rate: f64,
    /// R_min: smallest sphere radius kept, in voxels (≥ 0). Default **1** (no filter: medial
    /// radii are ≥ 1 voxel; see docs/packing.md for the cost/accuracy trade-off).
    /// The largest sphere of a grain is kept even if it is smaller.
    pub r_min_vox: f64,
    /// Detection tolerance for sphere pairs across a bond, in voxels (≥ 0): spheres i of grain a
    /// and j of grain b form a pair if |c_i − c_j| − r_i − r_j ≤ tolerance (overlap counts).
    /// Default **0.5**.
    pub bond_tolerance_vox: f64,
    /// Subtracted from every sphere radius, in voxels (≥ 0). A ball of radius EDT(p) reaches the
    /// centre of the nearest non-grain voxel; 0.5 makes the spheres of two bonded grains tangent
    /// instead of overlapping by up to one voxel. Default **0**.
    pub radius_shrink_vox: f64,
    /// Medial-axis pruning margin, in voxels (≥ 0): voxel p is a medial centre only if
    /// d(p) − max_q (d(q) − |q − p|) > margin over its 26 neighbours q. With margin 0 the local
    /// test keeps most voxels near curved surfaces (no 26-direction is exactly along the distance
    /// gradient); ridge voxels of the medial axis have a margin of ≈ 1 (sheets, lines) to 2
    /// (centres of balls). Default **0.5**.
    pub medial_margin_vox: f64,
    /// Re-insert, for every bond that the thinning lost, the medial sphere pair across it with
    /// the largest smaller radius (ignoring D and R_min), so that every bond of the grains stage
    /// keeps at least one sphere pair when the medial spheres allow it. Default **true**.
    pub keep_bonds: bool,
    /// Fragment threshold [voxels]: grains with fewer voxels are merged into the grain they are
    /// bonded to, or dropped when unbonded ([`crate::fragments`]), so that crumbs the packing
    /// cannot resolve do not set the DEM's time step. `None` (default): the volume of a ball of
    /// radius R_min, 4/3·π·R_min³; 0 turns the rule off.
    pub min_grain_volume_vox: Option<f64>,
    /// Thinning rule for D. Default [`DeletionRule::Coverage`].
    pub rule: DeletionRule,
    /// Connectivity enforcement. Default [`ConnectMode::Bridge`].
    pub connect: ConnectMode,
    /// Compute the accuracy metrics (volume, symmetric-difference and surface error) per grain.
    /// Default **true**.
    pub compute_metrics: bool,
    /// Sub-voxels per voxel edge for the metrics' voxelisation of the union of spheres (1–4).
    /// 1 uses the label grid itself. Default **1**.
    pub metrics_supersampling: u32,
}

impl Default for PackingParams {
    fn default() -> Self {
        Self {
            deletion_rate: 0.75,
            r_min_vox: 1.0,
            bond_tolerance_vox: 0.5,
            radius_shrink_vox: 0.0,
            medial_margin_vox: 0.5,
            keep_bonds: true,
            min_grain_volume_vox: None,
            rule: DeletionRule::Coverage,
            connect: ConnectMode::Bridge,
            compute_metrics: true,
            metrics_supersampling: 1,
        }
    }
}

/// Parameters that passed [`PackingParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidPackingParams(pub(crate) PackingParams);

impl ValidPackingParams {
    /// The checked parameters.
    pub fn get(&self) -> &PackingParams {
        &self.0
    }
}

impl PackingParams {
    /// Checks every field's range; returns the first violation.
    pub fn check(&self) -> Result<ValidPackingParams, PackingError> {
        let bad = |name, value: f64, expected| PackingError::BadParam {
            name,
            value,
            expected,
        };
        if !(self.deletion_rate.is_finite() && (0.0..=1.0).contains(&self.deletion_rate)) {
            return Err(bad(
                "deletion_rate",
                self.deletion_rate,
                "a number in [0, 1]",
            ));
        }
        for (name, v) in [
            ("r_min_vox", self.r_min_vox),
            ("bond_tolerance_vox", self.bond_tolerance_vox),
            ("radius_shrink_vox", self.radius_shrink_vox),
            ("medial_margin_vox", self.medial_margin_vox),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(name, v, "a finite number ≥ 0 (voxels)"));
            }
        }
        if self.radius_shrink_vox >= 1.0 {
            return Err(bad(
                "radius_shrink_vox",
                self.radius_shrink_vox,
                "a number in [0, 1) voxels (larger values delete one-voxel-thick parts)",
            ));
        }
        if let Some(v) = self.min_grain_volume_vox {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(
                    "min_grain_volume_vox",
                    v,
                    "a finite number ≥ 0 (voxels; 0 = keep every grain)",
                ));
            }
        }
        if !(1..=4).contains(&self.metrics_supersampling) {
            return Err(bad(
                "metrics_supersampling",
                self.metrics_supersampling as f64,
                "an integer in 1..=4",
            ));
        }
        Ok(ValidPackingParams(self.clone()))
    }
}
