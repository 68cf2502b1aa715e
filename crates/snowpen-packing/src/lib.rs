//! Medial-axis sphere packing of grains with the (D, R_min) filter; bonds re-expressed on
//! sphere pairs (the `packing` stage, science.md §3).
//!
//! # Method (per grain, in parallel; output in grain-id order)
//! 0. **Fragments.** Grains smaller than a ball of radius R_min (by default) are merged into
//!    the grain they are bonded to, or dropped when unbonded ([`fragments`]).
//! 1. **Distance map.** The grain is cut out of the label grid on its bounding box with a
//!    one-voxel margin; d(p) = exact Euclidean distance from voxel centre p to the nearest voxel
//!    centre *not in the grain* (pore, other grain or outside the volume). The ball B(p, d(p))
//!    contains no voxel centre outside the grain, so on the label grid the union of spheres never
//!    leaves the grain; as a continuous body it protrudes at most half a voxel past the voxel faces.
//! 2. **Medial balls.** p is a centre if no 26-neighbour q has d(q) ≥ d(p) + |q − p| − margin
//!    (otherwise the ball of q contains that of p). Radius r = d(p) − `radius_shrink_vox`.
//!    Balls are sorted by decreasing radius, ties in raster order (z, y, x).
//! 3. **Deletion rate D.** Three documented rules ([`DeletionRule`]); all keep every medial
//!    ball at D = 0 and delete more as D grows:
//!    - [`DeletionRule::Coverage`] (default): the balls ≥ R_min are ordered by lazy greedy
//!      marginal coverage (each step takes the ball covering the most grain voxel centres not
//!      yet covered; ties: larger radius). D deletes the last fraction D of that order: the first
//!      ⌈(1 − D)·n⌉ balls (at least one) are kept. Nested in D; count non-increasing in D and R_min.
//!    - [`DeletionRule::Nested`]: ρ(j, S) = min over selected balls i with r_i ≥ r_j of
//!      |c_j − c_i| / r_i. From S = {largest ball}, the ball of largest ρ (ties: larger radius,
//!      lower index) is selected next; its ρ then is its level λ (non-increasing along the order).
//!      Kept: λ > D. Every deleted ball lies within D·r_i of a kept ball i with r_i ≥ r_j (the
//!      guarantee of the sweep of science.md §3.2) and kept(D₂) ⊆ kept(D₁) for D₂ ≥ D₁.
//!    - [`DeletionRule::RadiusSweep`]: the literal sweep of science.md §3.2 (by decreasing radius,
//!      keep i, delete every not-yet-kept j with |c_j − c_i| < D·r_i). *Not* monotone: a unit
//!      test shows four balls where it keeps 2 at D = 0.5 and 3 at D = 0.7.
//! 4. **R_min.** Balls with r < R_min (voxels) are dropped, except the largest ball. With the
//!    nested rule a ball is only ever deleted by a larger one, so the D-guarantee survives the
//!    R_min filter and the kept set is nested in R_min too.
//! 5. **Connectivity** ([`ConnectMode`]). Default: if the union of the kept balls is not
//!    connected (overlap graph), the shortest chain of deleted balls (first from balls ≥ R_min,
//!    then from any medial ball) joining the largest ball's component to another is re-inserted,
//!    until connected. The report counts these bridging balls. Re-insertion can break the
//!    monotonicity in D/R_min; [`ConnectMode::DropDetached`] keeps it exact for the nested rule.
//! 6. **Bonds.** Sphere pairs per bond ([`bonds`]); with [`PackingParams::keep_bonds`] a bond the
//!    thinning lost gets back its best medial pair (counted in the report).
//!
//! Clumps take mass, centre of mass and principal inertia from the grain table (voxels), not
//! from the spheres. Bonds: see [`bonds`]. Metrics: see [`metrics`].
//!
//! # Units
//! Lengths in the artifact are metres; parameters ending in `_vox` are in voxels of the label
//! grid (isotropic grids only). The report gives radii in voxels and µm.
#![warn(missing_docs)]

pub mod bonds;
mod error;
pub mod fragments;
pub mod geom;
pub mod index;
pub mod io;
pub mod medial;
pub mod metrics;
mod params;
pub mod rigid;
pub mod select;
mod stage;

pub use error::PackingError;
pub use io::{
    read_external_csv, read_packing, require_all_bonds, write_external_csv, write_packing,
    BondCounts,
};
pub use params::{ConnectMode, DeletionRule, PackingParams, ValidPackingParams};
pub use stage::{run, run_view, GrainReport, PackingInput, PackingOutput, PackingReport};

/// Version of the packing stage's output; bump when outputs change (cache keys include it).
/// 2: fragments below the resolution merged into their bonded neighbour ([`fragments`]).
/// 3: `d` renamed `deletion_rate` (its name is in the key; outputs unchanged).
pub const STAGE_VERSION: u32 = 3;
