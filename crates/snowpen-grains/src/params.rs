//! Parameters of the `grains` stage, checked before they reach the algorithm.

use serde::{Deserialize, Serialize};

use crate::GrainsError;

/// What the distance map assumes lies beyond the border of the volume.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Border {
    /// Ice continues beyond the border (default): a sample's cut faces are not surfaces, so a
    /// grain cut by the border is not made thinner near it (which would fake necks there).
    #[default]
    Ice,
    /// Pore lies beyond the border: distances are bounded by the distance to the border.
    Pore,
}

/// How the area of a bond (the separating surface between two grains) is estimated.
///
/// Measured on digital cylinders of radius 3–5 voxels joining two balls, cut by the watershed
/// (area / πr², axis along x, along (1,1,0), along (1,1,1)): see `docs/grains.md`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BondAreaEstimator {
    /// Cauchy–Crofton with rim pairs (default): Σ over 26-neighbour voxel pairs (one voxel in
    /// each grain) of the Crofton weight of the pair's direction, plus **half** the weight of
    /// every pair that leaves the ice at the rim of the bond (one end in grain `a`, the other in
    /// the pore, and a voxel of grain `b` on a lattice path between them). Without that rim term
    /// a bond, a disc bounded by the pore, loses the diagonal pairs near its rim (−15…−25 % at
    /// r = 3–5 voxels); with it a flat digital disc is counted exactly up to the ±5 % angular
    /// error of the 26-direction Crofton quadrature, and a single face contact gets 0.93 δ².
    #[default]
    CroftonRim,
    /// Plain Cauchy–Crofton: only the pairs with both ends in the ice (what
    /// `snowpen_synth::measure_bonds` reports as true bond area). Biased low on small bonds.
    Crofton,
    /// Norm of the signed face-pair area vector Σ_k n_k^± e_k (oriented a → b). Exact for a flat
    /// digital disc normal to an axis; loses up to ≈ 20 % on inclined or curved bonds.
    FaceVector,
}

/// Parameters of the `grains` stage.
///
/// Defaults (see [`GrainsParams::default`]): `h_maxima_vox = 0.4`, `max_constriction_ratio = 0.9`,
/// round-neck rule `round_neck_max_constriction_ratio = 0.95`, `round_neck_max_area_ratio = 2`,
/// `round_neck_max_volume_ratio = 2.5`, `border = Ice`, `bond_area = CroftonRim`,
/// `min_bond_area_vox2 = 0.0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GrainsParams {
    /// Height h of the h-maxima filter on the distance map, in voxel edges (of the smallest
    /// edge if the grid is anisotropic). A maximum of the distance map seeds a watershed region
    /// only if its dynamic (how far one must descend from it to reach a higher maximum) exceeds
    /// h. Default 0.4: removes most digitisation ripples of the digital distance map while
    /// keeping grains whose neck is less than half a voxel thinner than the grain; chosen from
    /// a sweep h ∈ {0.3, 0.4, 0.5, 0.75, 1} on synthetic RG/DF/FC at 128³ (docs/grains.md).
    /// Must be ≥ 0.
    pub h_maxima_vox: f64,
    /// Constriction threshold c_t. The boundary between two regions is kept (a bond between two
    /// grains) only if `neck_radius / min(R_a, R_b) < c_t`, with `neck_radius` the radius of the
    /// largest ball passing from one region to the other (saddle of the distance map) and `R`
    /// each region's largest inscribed radius (both raw distance-map values, i.e. distances from
    /// voxel centres to the nearest pore voxel centre); otherwise the regions merge (most convex
    /// pair first). Default 0.9: splits through a convex body have ratios ≥ 0.85–0.95 on the
    /// digital distance map; true necks of the synthetic samples have median 0.63 (RG).
    /// Range (0, ∞); any value > 1 disables merging (plain watershed): the ratio never exceeds 1.
    pub max_constriction_ratio: f64,
    /// Upper constriction ratio c_r of the round-neck rule (off if ≤ `max_constriction_ratio`).
    /// A boundary with c_t ≤ ratio < c_r that would merge is kept if it is round: its
    /// rim-corrected Crofton area is at most `round_neck_max_area_ratio` · π r_n², with r_n the
    /// neck radius above (raw distance-map value, voxel edges). A neck between two fused
    /// spheres is a disc of radius ≈ r_n − ½ (area ratio < 1); a watershed cut across a flat
    /// ridge (a plate, a cylinder cut along its axis) is a strip of width ≫ its thickness 2 r_n
    /// (area ratio ≫ 1). Default 0.95: on PoreSpy's Boolean-model spheres every contact that
    /// c_t = 0.9 merged has a ratio in [0.9, 0.95) (docs/grains.md). Range [0, ∞).
    pub round_neck_max_constriction_ratio: f64,
    /// k of the round-neck rule: largest area / (π r_n²) of a kept round neck. Default 2.0
    /// (chosen with m on the PoreSpy benchmark and synthetic FC; docs/grains.md). Range (0, ∞).
    pub round_neck_max_area_ratio: f64,
    /// m of the round-neck rule: it keeps a boundary only if each of the two regions has a
    /// volume of at most m · (4/3) π R³ (R its largest inscribed radius, raw distance-map value):
    /// compact bodies such as fused spheres, not fragments of a plate. Default 2.5 (without it
    /// synthetic FC gains 8–9 % spurious grains at 256³). Range [0, ∞); 0 drops the condition.
    pub round_neck_max_volume_ratio: f64,
    /// What lies beyond the volume border for the distance map. Default [`Border::Ice`].
    pub border: Border,
    /// Bond area estimator written to the bond table. Default [`BondAreaEstimator::CroftonRim`].
    pub bond_area: BondAreaEstimator,
    /// Bonds whose area is below this many voxel faces (δ²) are dropped from the bond table (the
    /// grains stay separate, touching without cohesion). Default 0.0 (keep every contact).
    pub min_bond_area_vox2: f64,
}

impl Default for GrainsParams {
    fn default() -> Self {
        Self {
            h_maxima_vox: 0.4,
            max_constriction_ratio: 0.9,
            round_neck_max_constriction_ratio: 0.95,
            round_neck_max_area_ratio: 2.0,
            round_neck_max_volume_ratio: 2.5,
            border: Border::Ice,
            bond_area: BondAreaEstimator::CroftonRim,
            min_bond_area_vox2: 0.0,
        }
    }
}

/// [`GrainsParams`] that passed [`GrainsParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidGrainsParams(pub(crate) GrainsParams);

impl ValidGrainsParams {
    /// The checked parameters.
    pub fn params(&self) -> &GrainsParams {
        &self.0
    }
}

impl GrainsParams {
    /// Checks every field; returns the first invalid one as [`GrainsError::InvalidParameter`].
    pub fn check(&self) -> Result<ValidGrainsParams, GrainsError> {
        let bad = |name, value: f64, expected| GrainsError::InvalidParameter {
            name,
            value,
            expected,
        };
        if !(self.h_maxima_vox.is_finite() && self.h_maxima_vox >= 0.0) {
            return Err(bad(
                "h_maxima_vox",
                self.h_maxima_vox,
                "a finite number ≥ 0 (voxels)",
            ));
        }
        if !(self.max_constriction_ratio.is_finite() && self.max_constriction_ratio > 0.0) {
            return Err(bad(
                "max_constriction_ratio",
                self.max_constriction_ratio,
                "a finite number > 0 (values > 1 disable merging)",
            ));
        }
        if !(self.round_neck_max_constriction_ratio.is_finite()
            && self.round_neck_max_constriction_ratio >= 0.0)
        {
            return Err(bad(
                "round_neck_max_constriction_ratio",
                self.round_neck_max_constriction_ratio,
                "a finite number ≥ 0 (≤ max_constriction_ratio disables the round-neck rule)",
            ));
        }
        if !(self.round_neck_max_area_ratio.is_finite() && self.round_neck_max_area_ratio > 0.0) {
            return Err(bad(
                "round_neck_max_area_ratio",
                self.round_neck_max_area_ratio,
                "a finite number > 0 (area / (π r_n²))",
            ));
        }
        if !(self.round_neck_max_volume_ratio.is_finite()
            && self.round_neck_max_volume_ratio >= 0.0)
        {
            return Err(bad(
                "round_neck_max_volume_ratio",
                self.round_neck_max_volume_ratio,
                "a finite number ≥ 0 (volume / ((4/3) π R³); 0 = no volume condition)",
            ));
        }
        if !(self.min_bond_area_vox2.is_finite() && self.min_bond_area_vox2 >= 0.0) {
            return Err(bad(
                "min_bond_area_vox2",
                self.min_bond_area_vox2,
                "a finite number ≥ 0 (voxel faces)",
            ));
        }
        Ok(ValidGrainsParams(self.clone()))
    }
}
