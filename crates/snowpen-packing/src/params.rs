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
    #[default]
    Nested,
    /// The literal sweep of science.md §3.2: by decreasing radius, keep sphere i and delete every
    /// not-yet-kept j with |c_j − c_i| < D·r_i. Not monotone in D in general (see the docs);
    /// kept for comparison.
    RadiusSweep,
}

/// User parameters of the packing stage. Every field has a documented default ([`Default`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PackingParams {
    /// Deletion rate D ∈ [0, 1] (dimensionless). 0 keeps every medial sphere; larger values
    /// delete more (a kept sphere i removes the spheres whose centres lie within D·r_i of its
    /// centre). Default **0.7**.
    pub d: f64,
    /// R_min: smallest sphere radius kept, in voxels (≥ 0). Default **2**.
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
    /// d(p) − max_q (d(q) − |q − p|) > margin over its 26 neighbours q. Default **0**.
    pub medial_margin_vox: f64,
    /// Thinning rule for D. Default [`DeletionRule::Nested`].
    pub rule: DeletionRule,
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
            d: 0.7,
            r_min_vox: 2.0,
            bond_tolerance_vox: 0.5,
            radius_shrink_vox: 0.0,
            medial_margin_vox: 0.0,
            rule: DeletionRule::Nested,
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
        if !(self.d.is_finite() && (0.0..=1.0).contains(&self.d)) {
            return Err(bad("d", self.d, "a number in [0, 1]"));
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
