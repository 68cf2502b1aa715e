//! The `grains` stage: splitting the ice phase into grains at geometric necks, with the bond
//! table and each grain's rigid-body properties (science.md §2, §3.5).
//!
//! Pipeline of [`run`] (every step deterministic, independent of the rayon thread count):
//! 1. exact Euclidean distance map of the ice (`snowpen_core::voxel::edt_squared`);
//! 2. over-segmentation by a marker-controlled watershed of the distance map, markers = maxima of
//!    dynamic > h (h-maxima), priority flood with a FIFO tie-break ([`watershed`]);
//! 3. region adjacency graph (petgraph) with per-pair interface statistics measured by
//!    `snowpen_core::interfaces` (the code the synthetic ground truth uses too): cut and rim pair
//!    counts per direction for the Crofton area, neck radius (saddle of the distance map), each
//!    region's largest inscribed radius;
//! 4. neck criterion: the boundary between two regions is kept only where the ice constricts,
//!    `neck radius / min(R_a, R_b) < c_t`; other pairs merge greedily, most convex first;
//! 5. bond table (a < b, area, centroid, normal a → b, neck radius) and grain table (volume,
//!    mass, centre of mass, inertia with each voxel's own cube inertia, principal frame, largest
//!    inscribed radius, border flag).
//!
//! Not implemented: the optional surface-curvature refinement of the neck criterion.
//!
//! Memory: input phases (1 byte/voxel) + ice mask (1, freed after the distance map) + distance
//! map (4) + labels (4) + the flood front (4 bytes per queued voxel); measured peak 10.6
//! bytes/voxel at 512³ (docs/grains.md).
#![warn(missing_docs)]

mod crofton;
mod error;
pub mod eval;
mod grid;
mod params;
mod props;
mod rag;
mod watershed;

pub use error::GrainsError;
pub use params::{BondAreaEstimator, Border, GrainsParams, ValidGrainsParams};
pub use watershed::{watershed, Watershed};

use ndarray::{Array3, ArrayView3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use snowpen_core::voxel::{edt_squared, Outside};
use snowpen_core::{Bond, GrainProps, Phase, Progress, Volume, VolumeView};

/// Version of the `grains` stage outputs; bump whenever they change for the same inputs.
pub const STAGE_VERSION: u32 = 2;

/// Counts and totals of one `grains` run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GrainsSummary {
    /// Number of ice voxels.
    pub ice_voxels: u64,
    /// Ice volume [m³].
    pub ice_volume_m3: f64,
    /// Regions of the watershed over-segmentation (before merging).
    pub watershed_regions: u32,
    /// Merges performed by the neck criterion.
    pub merges: u32,
    /// Grains in the output.
    pub grains: u32,
    /// Bonds in the output.
    pub bonds: u32,
    /// Grains touching the volume border (cut, incomplete shape).
    pub grains_touching_boundary: u32,
    /// Mean coordination number 2·bonds / grains (0 if there is no grain).
    pub mean_coordination: f64,
    /// Sum of all bond areas [m²].
    pub total_bond_area_m2: f64,
}

/// Output of the `grains` stage.
#[derive(Debug, Clone)]
pub struct GrainsOutput {
    /// Grain label per voxel (0 = not ice), ids 1..=n numbered in raster order (z, y, x) of each
    /// grain's first voxel; same geometry as the input.
    pub labels: Volume<u32>,
    /// One entry per grain, `grains[g - 1].id == g`.
    pub grains: Vec<GrainProps>,
    /// Bonds sorted by `(a, b)`, `a < b`.
    pub bonds: Vec<Bond>,
    /// Counts and totals.
    pub summary: GrainsSummary,
}

/// Squared distance map of the ice of `phases`, in units of the smallest voxel edge (returned
/// as the second value, [m]). Falls back to [`Border::Pore`] if some ice has no pore voxel in
/// reach (all-ice volume with [`Border::Ice`]), so that every distance is finite.
fn ice_distance(phases: &VolumeView<'_, u8>, border: Border) -> (Array3<f32>, f64) {
    let unit = phases
        .voxel_size_m
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    let spacing = phases.voxel_size_m.map(|v| v / unit);
    let mask = phases.data.mapv(|c| c == Phase::Ice.code());
    let outside = match border {
        Border::Ice => Outside::Foreground,
        Border::Pore => Outside::Background,
    };
    let mut d2 = edt_squared(mask.view(), spacing, outside);
    if d2.iter().any(|v| v.is_infinite()) {
        d2 = edt_squared(mask.view(), spacing, Outside::Background);
    }
    (d2, unit)
}

/// Bond table of any label grid (0 = not ice, labels ≥ 1), measured exactly as [`run`] measures
/// its output bonds: per pair of touching labels, area by `estimator`, centroid, normal a → b and
/// neck radius (saddle of the distance map of the labelled voxels, with `border`).
///
/// Use it to measure ground-truth labels with the same estimator as the stage output.
pub fn measure_bonds(
    labels: &Volume<u32>,
    estimator: BondAreaEstimator,
    border: Border,
) -> Vec<Bond> {
    let ice = labels.data.mapv(|l| Phase::Ice.code() * (l > 0) as u8);
    let phases = labels.map_like(ice).expect("same shape");
    let (d2, unit_m) = ice_distance(&phases.view(), border);
    drop(phases);
    let regions = labels.data.iter().copied().max().unwrap_or(0);
    let dirs = crofton::Directions::new(labels.voxel_size_m);
    let adj = rag::adjacency(labels.data.view(), d2.view(), regions);
    let mut keys: Vec<(u32, u32)> = adj.pairs.keys().copied().collect();
    keys.sort_unstable();
    keys.iter()
        .map(|k| {
            bond_from_stats(
                k.0,
                k.1,
                &adj.pairs[k],
                estimator,
                &dirs,
                labels.voxel_size_m,
                labels.origin_m,
                unit_m,
            )
        })
        .collect()
}

/// A [`Bond`] between labels `lo < hi` from their pair statistics.
#[allow(clippy::too_many_arguments)]
fn bond_from_stats(
    lo: u32,
    hi: u32,
    st: &rag::PairStats,
    estimator: BondAreaEstimator,
    dirs: &crofton::Directions,
    voxel: [f64; 3],
    origin: [f64; 3],
    unit_m: f64,
) -> Bond {
    let area_m2 = match estimator {
        BondAreaEstimator::CroftonRim => st.crofton_rim_area_m2(dirs),
        BondAreaEstimator::Crofton => st.crofton_area_m2(dirs),
        BondAreaEstimator::FaceVector => st.face_vector_area_m2(voxel),
    };
    Bond {
        a: lo,
        b: hi,
        area_m2,
        centroid_m: st.iface.centroid_m(voxel, origin),
        normal: st.normal(dirs),
        neck_radius_m: (st.saddle_d2() as f64).sqrt() * unit_m,
    }
}

/// Runs the `grains` stage on a phases grid (codes of [`Phase`]; ice = 1).
///
/// Errors: an unknown phase code (names the voxel), more than `u32::MAX − 4` voxels, an empty
/// grid. A grid without ice gives an empty grain and bond table.
pub fn run(
    phases: &Volume<u8>,
    params: &ValidGrainsParams,
    progress: &dyn Progress,
) -> Result<GrainsOutput, GrainsError> {
    run_view(&phases.view(), params, progress)
}

/// [`run`] on borrowed phase codes (e.g. a numpy array). A C-order view (`(z, y, x)`, x
/// fastest) is read in place; any other layout is first copied into C order (the stage's
/// passes need contiguous rows). Same output bits either way.
pub fn run_view(
    phases: &VolumeView<'_, u8>,
    params: &ValidGrainsParams,
    progress: &dyn Progress,
) -> Result<GrainsOutput, GrainsError> {
    run_inner(phases, None, params, progress)
}

/// [`run`] with the watershed and the neck criterion on a caller's squared distance map
/// `split_d2` (units of the smallest voxel edge, squared) instead of the ice's exact EDT: e.g. a
/// distance map of a smoothed or regularised surface. It must have the shape of `phases`, be
/// finite, > 0 on every ice voxel and 0 elsewhere. Bond neck radii are the saddles of `split_d2`;
/// grain inscribed radii still come from the exact EDT of the ice.
pub fn run_with_distance(
    phases: &Volume<u8>,
    split_d2: ArrayView3<'_, f32>,
    params: &ValidGrainsParams,
    progress: &dyn Progress,
) -> Result<GrainsOutput, GrainsError> {
    run_inner(&phases.view(), Some(split_d2), params, progress)
}

fn run_inner(
    phases: &VolumeView<'_, u8>,
    split_d2: Option<ArrayView3<'_, f32>>,
    params: &ValidGrainsParams,
    progress: &dyn Progress,
) -> Result<GrainsOutput, GrainsError> {
    let data = phases.data.as_standard_layout();
    let phases = &VolumeView {
        data: data.view(),
        voxel_size_m: phases.voxel_size_m,
        origin_m: phases.origin_m,
    };
    let p = params.params();
    let shape = phases.shape();
    if phases.is_empty() {
        return Err(GrainsError::EmptyVolume { shape });
    }
    // Three label values are reserved by the flood (pore, not-a-maximum, visiting).
    let max = u32::MAX as usize - 4;
    if phases.len() > max {
        return Err(GrainsError::VolumeTooLarge {
            voxels: phases.len(),
            max,
        });
    }
    if let Some((idx, &code)) = phases.data.indexed_iter().find(|(_, &c)| c > 2) {
        return Err(GrainsError::UnknownPhaseCode {
            index: [idx.0, idx.1, idx.2],
            code,
        });
    }
    if let Some(s) = &split_d2 {
        if s.dim() != phases.data.dim() {
            return Err(GrainsError::DistanceMapShape {
                shape: [s.dim().0, s.dim().1, s.dim().2],
                expected: shape,
            });
        }
        if let Some(((k, j, i), &v)) =
            s.indexed_iter()
                .zip(phases.data.iter())
                .find_map(|((idx, v), &c)| {
                    let ice = c == Phase::Ice.code();
                    let bad = !v.is_finite() || (ice && *v <= 0.0) || (!ice && *v != 0.0);
                    bad.then_some((idx, v))
                })
        {
            return Err(GrainsError::DistanceMapValue {
                index: [k, j, i],
                value: v,
            });
        }
    }
    progress.begin("grains: distance map", 1);
    let (d2, unit_m) = ice_distance(phases, p.border);
    progress.advance(1);
    // A caller's map is read in place when it is in C order (copied otherwise).
    let split = split_d2.as_ref().map(|s| s.as_standard_layout());
    let sd2 = split.as_ref().map_or(d2.view(), |s| s.view());

    progress.begin("grains: watershed", 1);
    let Watershed {
        mut labels,
        regions,
    } = watershed(sd2, p.h_maxima_vox);
    progress.advance(1);

    progress.begin("grains: adjacency and merging", 1);
    let dirs = crofton::Directions::new(phases.voxel_size_m);
    let adj = rag::adjacency(labels.view(), sd2, regions);
    let rule = rag::MergeRule {
        max_ratio: p.max_constriction_ratio,
        round_max_ratio: p.round_neck_max_constriction_ratio,
        round_max_area_ratio: p.round_neck_max_area_ratio,
        round_max_volume_ratio: if p.round_neck_max_volume_ratio > 0.0 {
            p.round_neck_max_volume_ratio
        } else {
            f64::INFINITY
        },
        voxel_unit3: phases.voxel_size_m.iter().product::<f64>() / unit_m.powi(3),
        weight_unit2: dirs.weight_m2.map(|w| w / (unit_m * unit_m)),
    };
    let merged = rag::merge_regions(adj, &rule);
    progress.advance(1);

    // Renumber grains 1..=n in raster order of their first voxel.
    let mut new_id = vec![0u32; regions as usize + 1];
    let mut grains = 0u32;
    for l in labels.iter_mut() {
        if *l != 0 {
            let r = merged.representative[*l as usize] as usize;
            if new_id[r] == 0 {
                grains += 1;
                new_id[r] = grains;
            }
            *l = new_id[r];
        }
    }

    progress.begin("grains: grain properties", 1);
    let grain_table = props::grain_props(
        labels.view(),
        d2.view(),
        grains,
        phases.voxel_size_m,
        phases.origin_m,
        unit_m,
    );
    progress.advance(1);

    let voxel = phases.voxel_size_m;
    let min_area_m2 = p.min_bond_area_vox2 * unit_m * unit_m;
    let mut bonds: Vec<Bond> = merged
        .pairs
        .par_iter()
        .filter_map(|&((lo, hi), ref st)| {
            let mut bond = bond_from_stats(
                lo,
                hi,
                st,
                p.bond_area,
                &dirs,
                voxel,
                phases.origin_m,
                unit_m,
            );
            if bond.area_m2 < min_area_m2 {
                return None;
            }
            let (a, b) = (new_id[lo as usize], new_id[hi as usize]);
            if a > b {
                bond.normal = bond.normal.map(|v| -v);
            }
            bond.a = a.min(b);
            bond.b = a.max(b);
            Some(bond)
        })
        .collect();
    bonds.sort_by_key(|b| (b.a, b.b));

    let ice_voxels: u64 = grain_table.iter().map(|g| g.voxel_count).sum();
    let summary = GrainsSummary {
        ice_voxels,
        ice_volume_m3: ice_voxels as f64 * phases.voxel_volume_m3(),
        watershed_regions: regions,
        merges: merged.merges,
        grains,
        bonds: bonds.len() as u32,
        grains_touching_boundary: grain_table.iter().filter(|g| g.touches_boundary).count() as u32,
        mean_coordination: if grains > 0 {
            2.0 * bonds.len() as f64 / grains as f64
        } else {
            0.0
        },
        total_bond_area_m2: bonds.iter().map(|b| b.area_m2).sum(),
    };
    let labels = phases
        .map_like(labels)
        .expect("labels have the shape of the input");
    Ok(GrainsOutput {
        labels,
        grains: grain_table,
        bonds,
        summary,
    })
}
