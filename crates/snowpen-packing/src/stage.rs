//! The `packing` stage: grain labels + grain table + bond table → [`Packing`] + [`PackingReport`].

use crate::bonds::{bond_pairs, interface_voxels};
use crate::fragments::{defragment, FragmentReport};
use crate::index::PointIndex;
use crate::medial::{label_boxes, Ball, GrainPatch};
use crate::metrics::{shape_counts, ShapeCounts};
use crate::params::{PackingParams, ValidPackingParams};
use crate::rigid::clump_from_grain;
use crate::select::{reconnect, thin};
use crate::PackingError;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use snowpen_core::{Bond, GrainProps, Packing, PackingBond, Progress, Sphere, Volume, VolumeView};
use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

/// Inputs of the packing stage (the `grains` artifact).
#[derive(Debug, Clone, Copy)]
pub struct PackingInput<'a> {
    /// Grain labels (0 = not ice), isotropic voxels.
    pub labels: &'a Volume<u32>,
    /// One entry per label present in `labels` (rigid-body properties from the voxels).
    pub grains: &'a [GrainProps],
    /// Bonds between grains (`a < b`).
    pub bonds: &'a [Bond],
}

/// Output of [`run`].
#[derive(Debug, Clone, PartialEq)]
pub struct PackingOutput {
    /// The packing artifact.
    pub packing: Packing,
    /// What was done and how accurate it is.
    pub report: PackingReport,
}

/// Per-grain figures of a packing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GrainReport {
    /// Grain id.
    pub id: u32,
    /// Grain voxels.
    pub voxel_count: u64,
    /// Medial balls found (before R_min and D).
    pub medial_spheres: usize,
    /// Spheres kept.
    pub spheres: usize,
    /// Smallest kept radius [voxels].
    pub smallest_radius_vox: f64,
    /// Largest kept radius [voxels].
    pub largest_radius_vox: f64,
    /// Spheres re-inserted to keep the union connected.
    pub bridging_spheres: usize,
    /// Of those, spheres below R_min.
    pub bridging_below_r_min: usize,
    /// Spheres re-inserted to keep a bond ([`PackingParams::keep_bonds`]).
    pub bond_spheres: usize,
    /// Whether the union of the kept spheres is connected.
    pub connected: bool,
    /// Voxel comparison of the union of spheres with the grain (if metrics were computed).
    pub shape: Option<ShapeCounts>,
}

/// Wall time of the phases of [`run`] [s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct PhaseTimings {
    /// Validation, per-grain distance maps, medial balls and thinning.
    pub medial_and_thinning: f64,
    /// Interface voxels, sphere pairs, bond re-insertion.
    pub bonds: f64,
    /// Accuracy metrics.
    pub metrics: f64,
}

/// Report of one packing run (serde: written next to the artifact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PackingReport {
    /// Parameters used.
    pub params: PackingParams,
    /// Voxel edge [m].
    pub voxel_m: f64,
    /// Number of grains (clumps).
    pub grain_count: usize,
    /// Medial balls over all grains (before R_min and D).
    pub medial_spheres: usize,
    /// Spheres kept.
    pub sphere_count: usize,
    /// Mean spheres per grain.
    pub spheres_per_grain_mean: f64,
    /// Largest number of spheres in one grain.
    pub spheres_per_grain_max: usize,
    /// Smallest sphere radius [voxels].
    pub smallest_radius_vox: f64,
    /// Smallest sphere radius [µm].
    pub smallest_radius_um: f64,
    /// Volume-weighted volume error Σ|G \ U| / Σ|G| (None without metrics).
    pub volume_error: Option<f64>,
    /// Volume-weighted symmetric-difference error Σ|G Δ U| / Σ|G|.
    pub symmetric_difference_error: Option<f64>,
    /// Area-weighted surface error Σ|S_U − S_G| / Σ S_G.
    pub surface_error: Option<f64>,
    /// Fragments merged into their bonded neighbour or dropped before the packing
    /// ([`crate::fragments`]); the grain and bond counts below are after this rule.
    #[serde(default)]
    pub fragments: FragmentReport,
    /// Bonds of the grains stage (after fragments were merged).
    pub bond_count: usize,
    /// Bonds with at least one sphere pair.
    pub bonds_with_pairs: usize,
    /// bonds_with_pairs / bond_count (1 when there is no bond).
    pub bond_coverage: f64,
    /// Sphere pairs over all bonds.
    pub sphere_pairs: usize,
    /// Bonds that got no sphere pair (a modelling error).
    pub lost_bonds: Vec<(u32, u32)>,
    /// Grains whose union of spheres could not be made connected.
    pub disconnected_grains: Vec<u32>,
    /// Spheres re-inserted for connectivity, all grains.
    pub bridging_spheres: usize,
    /// Of those, spheres below R_min.
    pub bridging_below_r_min: usize,
    /// Bonds that the thinning alone lost (before [`PackingParams::keep_bonds`] re-inserted pairs).
    pub lost_bonds_by_thinning: Vec<(u32, u32)>,
    /// Spheres re-inserted to keep bonds, all grains.
    pub bond_spheres_added: usize,
    /// Wall time of the stage [s] (not deterministic; everything else is).
    pub runtime_s: f64,
    /// Wall time per phase [s] (not deterministic).
    pub timings_s: PhaseTimings,
    /// Per-grain figures, by grain id.
    pub grains: Vec<GrainReport>,
}

/// Runs the packing stage (see the crate docs for the method).
///
/// Per grain (in parallel, results in grain-id order): distance map on the grain's box, medial
/// balls, thinning (rule at rate D, R_min, connectivity), optional metrics. Then clumps from the
/// grain table and sphere pairs for every bond. Errors on anisotropic voxels, inconsistent grain
/// or bond tables.
pub fn run(
    input: &PackingInput,
    params: &ValidPackingParams,
    progress: &dyn Progress,
) -> Result<PackingOutput, PackingError> {
    run_view(
        &input.labels.view(),
        input.grains,
        input.bonds,
        params,
        progress,
    )
}

/// [`run`] on borrowed grain labels (e.g. a numpy array) with the grain and bond tables of
/// [`PackingInput`]. A C-order view (`(z, y, x)`, x fastest) is read in place; any other layout
/// is first copied into C order. Same output bits either way.
pub fn run_view(
    labels: &VolumeView<'_, u32>,
    grains: &[GrainProps],
    bonds: &[Bond],
    params: &ValidPackingParams,
    progress: &dyn Progress,
) -> Result<PackingOutput, PackingError> {
    let t0 = Instant::now();
    let p = params.get();
    let data = labels.data.as_standard_layout();
    let labels = VolumeView {
        data: data.view(),
        voxel_size_m: labels.voxel_size_m,
        origin_m: labels.origin_m,
    };
    let voxel_m = labels
        .isotropic_voxel_m()
        .ok_or(PackingError::AnisotropicVoxels(labels.voxel_size_m))?;

    let mut grains: Vec<&GrainProps> = grains.iter().collect();
    grains.sort_by_key(|g| g.id);
    for w in grains.windows(2) {
        if w[0].id == w[1].id {
            return Err(PackingError::DuplicateGrain(w[0].id));
        }
    }
    let ids: BTreeSet<u32> = grains.iter().map(|g| g.id).collect();
    check_bonds(bonds, &ids)?;

    let max_label = labels
        .data
        .iter()
        .copied()
        .max()
        .unwrap_or(0)
        .max(ids.last().copied().unwrap_or(0));
    let (boxes, first) = label_boxes(labels.data.view(), max_label);
    for (l, b) in boxes.iter().enumerate() {
        if b.is_some() && !ids.contains(&(l as u32)) {
            return Err(PackingError::UnknownLabel {
                label: l as u32,
                voxel: first[l],
            });
        }
    }
    for g in &grains {
        if g.id == 0 || boxes[g.id as usize].is_none() {
            return Err(PackingError::EmptyGrain { id: g.id });
        }
    }

    // Fragments below the resolution join their bonded neighbour (or leave).
    let sorted: Vec<GrainProps> = grains.iter().map(|g| (*g).clone()).collect();
    let threshold_vox = p
        .min_grain_volume_vox
        .unwrap_or(4.0 / 3.0 * std::f64::consts::PI * p.r_min_vox.powi(3));
    let defrag = defragment(&labels, &sorted, bonds, threshold_vox);
    let labels: VolumeView<'_, u32> = match &defrag.labels {
        Some(relabelled) => relabelled.view(),
        None => labels,
    };
    let boxes = if defrag.labels.is_some() {
        label_boxes(labels.data.view(), max_label).0
    } else {
        boxes
    };
    let grains: Vec<&GrainProps> = defrag.grains.iter().collect();
    let input_bonds: &[Bond] = &defrag.bonds;

    progress.begin("packing", grains.len() as u64);
    let mut work: Vec<GrainWork> = grains
        .par_iter()
        .map(|g| {
            let bbox = boxes[g.id as usize].expect("checked above");
            let w = thin_grain(&labels, g.id, bbox, p);
            progress.advance(1);
            w
        })
        .collect();
    let t_thin = t0.elapsed().as_secs_f64();

    // Bonds, in voxel units (centres [x, y, z] of voxel (k, j, i) at (i + ½, j + ½, k + ½)).
    let t1 = Instant::now();
    let interfaces = if input_bonds.is_empty() {
        BTreeMap::new()
    } else {
        interface_voxels(labels.data.view(), |k, j, i| {
            [i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5]
        })
    };
    let bond_list: Vec<(u32, u32, f64)> =
        input_bonds.iter().map(|b| (b.a, b.b, b.area_m2)).collect();
    let check = Some((&interfaces, 1.0 + p.bond_tolerance_vox));
    let (spheres_vox, ranges) = assemble(&work);
    let (mut bonds, mut lost) = find_bond_pairs(
        &spheres_vox,
        &ranges,
        bond_list.iter().copied(),
        p.bond_tolerance_vox,
        check,
    );
    let lost_by_thinning = lost.clone();
    let mut bond_spheres_added = 0;
    let mut spheres_vox = spheres_vox;
    if p.keep_bonds && !lost.is_empty() {
        let pos: BTreeMap<u32, usize> = work.iter().enumerate().map(|(i, w)| (w.id, i)).collect();
        for &(a, b) in &lost {
            let (wa, wb) = (&work[pos[&a]], &work[pos[&b]]);
            if let Some((i, j)) = best_medial_pair(wa, wb, p.bond_tolerance_vox, &interfaces) {
                for (g, m) in [(pos[&a], i), (pos[&b], j)] {
                    if !work[g].keep[m] {
                        work[g].keep[m] = true;
                        work[g].report.bond_spheres += 1;
                        bond_spheres_added += 1;
                    }
                }
            }
        }
        // The added spheres may leave a union disconnected: repair those grains again.
        work.par_iter_mut()
            .filter(|w| w.report.bond_spheres > 0)
            .for_each(|w| {
                let centers: Vec<[f64; 3]> = w.medial.iter().map(|b| b.center).collect();
                let index = PointIndex::new(&centers);
                let t = reconnect(&w.medial, &mut w.keep, &index, p.r_min_vox);
                w.report.bridging_spheres += t.bridging;
                w.report.bridging_below_r_min += t.bridging_below_r_min;
                w.report.connected = t.connected;
            });
        let ranges;
        (spheres_vox, ranges) = assemble(&work);
        (bonds, lost) = find_bond_pairs(
            &spheres_vox,
            &ranges,
            bond_list.iter().copied(),
            p.bond_tolerance_vox,
            check,
        );
    }
    drop(interfaces);
    let t_bonds = t1.elapsed().as_secs_f64();

    // Metrics on the final sphere sets.
    let t2 = Instant::now();
    work.par_iter_mut().for_each(|w| {
        let balls: Vec<Ball> = w.kept_balls();
        w.report.spheres = balls.len();
        w.report.smallest_radius_vox = balls.iter().map(|b| b.radius).fold(f64::INFINITY, f64::min);
        w.report.largest_radius_vox = balls.iter().map(|b| b.radius).fold(0.0, f64::max);
        if p.compute_metrics {
            let bbox = boxes[w.id as usize].expect("checked above");
            let patch = GrainPatch::mask_only(labels.data.view(), w.id, bbox);
            w.report.shape = Some(shape_counts(
                &patch,
                &balls,
                p.metrics_supersampling,
                voxel_m,
            ));
        }
    });
    let t_metrics = t2.elapsed().as_secs_f64();

    // To metres.
    let to_m = |v: [f64; 3]| {
        [
            labels.origin_m[0] + v[0] * voxel_m,
            labels.origin_m[1] + v[1] * voxel_m,
            labels.origin_m[2] + v[2] * voxel_m,
        ]
    };
    let spheres: Vec<Sphere> = spheres_vox
        .iter()
        .map(|s| Sphere {
            center_m: to_m(s.center_m),
            radius_m: s.radius_m * voxel_m,
            clump: s.clump,
        })
        .collect();
    let clumps = grains.iter().map(|g| clump_from_grain(g)).collect();
    let reports: Vec<GrainReport> = work.into_iter().map(|w| w.report).collect();
    let mut report = summarise(
        p,
        voxel_m,
        &spheres,
        reports,
        input_bonds.len(),
        &bonds,
        &lost,
        t0,
    );
    report.lost_bonds_by_thinning = lost_by_thinning;
    report.fragments = defrag.report.clone();
    report.bond_spheres_added = bond_spheres_added;
    report.timings_s = PhaseTimings {
        medial_and_thinning: t_thin,
        bonds: t_bonds,
        metrics: t_metrics,
    };
    Ok(PackingOutput {
        packing: Packing {
            spheres,
            clumps,
            bonds,
            lost_bonds: lost,
        },
        report,
    })
}

/// One grain between the phases of [`run`].
struct GrainWork {
    id: u32,
    /// Medial balls (voxel units), sorted by decreasing radius.
    medial: Vec<Ball>,
    /// Which medial balls are kept.
    keep: Vec<bool>,
    report: GrainReport,
}

impl GrainWork {
    fn kept_balls(&self) -> Vec<Ball> {
        self.medial
            .iter()
            .zip(&self.keep)
            .filter(|(_, &k)| k)
            .map(|(b, _)| *b)
            .collect()
    }
}

/// Spheres (voxel units) of all grains, grouped by grain, and each grain's index range.
fn assemble(work: &[GrainWork]) -> (Vec<Sphere>, BTreeMap<u32, std::ops::Range<usize>>) {
    let mut spheres = Vec::new();
    let mut ranges = BTreeMap::new();
    for w in work {
        let start = spheres.len();
        for b in w.kept_balls() {
            spheres.push(Sphere {
                center_m: b.center,
                radius_m: b.radius,
                clump: w.id,
            });
        }
        ranges.insert(w.id, start..spheres.len());
    }
    (spheres, ranges)
}

/// The medial pair across bond (a, b) with the largest smaller radius (ties: larger sum, then
/// lower indices), as indices into the two medial lists.
fn best_medial_pair(
    wa: &GrainWork,
    wb: &GrainWork,
    tolerance_vox: f64,
    interfaces: &BTreeMap<(u32, u32), Vec<[f64; 3]>>,
) -> Option<(usize, usize)> {
    let as_spheres = |w: &GrainWork| -> Vec<(u32, Sphere)> {
        w.medial
            .iter()
            .enumerate()
            .map(|(i, b)| {
                (
                    i as u32,
                    Sphere {
                        center_m: b.center,
                        radius_m: b.radius,
                        clump: w.id,
                    },
                )
            })
            .collect()
    };
    let (sa, sb) = (as_spheres(wa), as_spheres(wb));
    let centres: Vec<[f64; 3]> = sb.iter().map(|s| s.1.center_m).collect();
    let index_b = PointIndex::new(&centres);
    let r_max_b = wb.medial.first().map(|b| b.radius).unwrap_or(0.0);
    let pts = interfaces
        .get(&(wa.id, wb.id))
        .map(|v| v.as_slice())
        .unwrap_or(&[]);
    let iface = PointIndex::new(pts);
    let pairs = bond_pairs(
        &sa,
        &sb,
        &index_b,
        r_max_b,
        tolerance_vox,
        Some((&iface, pts)),
        1.0 + tolerance_vox,
    );
    pairs
        .into_iter()
        .map(|(i, j)| (i as usize, j as usize))
        .max_by(|&(i, j), &(k, l)| {
            let (ri, rj, rk, rl) = (
                wa.medial[i].radius,
                wb.medial[j].radius,
                wa.medial[k].radius,
                wb.medial[l].radius,
            );
            ri.min(rj)
                .total_cmp(&rk.min(rl))
                .then((ri + rj).total_cmp(&(rk + rl)))
                .then((k, l).cmp(&(i, j)))
        })
}

fn check_bonds(bonds: &[Bond], ids: &BTreeSet<u32>) -> Result<(), PackingError> {
    let mut seen = BTreeSet::new();
    for b in bonds {
        if b.a >= b.b {
            return Err(PackingError::BadBond {
                a: b.a,
                b: b.b,
                problem: "expected a < b",
            });
        }
        for id in [b.a, b.b] {
            if !ids.contains(&id) {
                return Err(PackingError::BondUnknownGrain {
                    a: b.a,
                    b: b.b,
                    missing: id,
                });
            }
        }
        if !(b.area_m2.is_finite() && b.area_m2 >= 0.0) {
            return Err(PackingError::BadBond {
                a: b.a,
                b: b.b,
                problem: "area_m2 must be finite and ≥ 0",
            });
        }
        if !seen.insert((b.a, b.b)) {
            return Err(PackingError::BadBond {
                a: b.a,
                b: b.b,
                problem: "listed twice",
            });
        }
    }
    Ok(())
}

fn thin_grain(
    labels: &VolumeView<'_, u32>,
    id: u32,
    bbox: crate::medial::BBox,
    p: &PackingParams,
) -> GrainWork {
    let patch = GrainPatch::new(labels.data.view(), id, bbox);
    let medial = patch.medial_balls(p.medial_margin_vox, p.radius_shrink_vox);
    let t = thin(
        &medial,
        p.rule,
        p.deletion_rate,
        p.r_min_vox,
        p.connect,
        &patch,
    );
    let mut keep = vec![false; medial.len()];
    for &i in &t.kept {
        keep[i] = true;
    }
    let report = GrainReport {
        id,
        voxel_count: patch.voxel_count(),
        medial_spheres: medial.len(),
        spheres: t.kept.len(),
        smallest_radius_vox: f64::NAN,
        largest_radius_vox: f64::NAN,
        bridging_spheres: t.bridging,
        bridging_below_r_min: t.bridging_below_r_min,
        bond_spheres: 0,
        connected: t.connected,
        shape: None,
    };
    GrainWork {
        id,
        medial,
        keep,
        report,
    }
}

/// Interface voxel centres per label pair and the reach [m] a contact point may have from them.
pub(crate) type InterfaceCheck<'a> = (&'a BTreeMap<(u32, u32), Vec<[f64; 3]>>, f64);

/// Sphere pairs for every bond `(a, b, area)`; returns the bonds with pairs and the lost ones.
pub(crate) fn find_bond_pairs(
    spheres: &[Sphere],
    ranges: &BTreeMap<u32, std::ops::Range<usize>>,
    bonds: impl Iterator<Item = (u32, u32, f64)>,
    tolerance_m: f64,
    interfaces: Option<InterfaceCheck>,
) -> (Vec<PackingBond>, Vec<(u32, u32)>) {
    let mut bonds: Vec<(u32, u32, f64)> = bonds.collect();
    bonds.sort_by_key(|x| (x.0, x.1)); // canonical order: by (a, b)
    let members = |id: u32| -> Vec<(u32, Sphere)> {
        ranges[&id]
            .clone()
            .map(|i| (i as u32, spheres[i]))
            .collect()
    };
    type Found = (u32, u32, f64, Vec<(u32, u32)>);
    let results: Vec<Found> = bonds
        .par_iter()
        .map(|&(a, b, area)| {
            let sa = members(a);
            let sb = members(b);
            let centres: Vec<[f64; 3]> = sb.iter().map(|s| s.1.center_m).collect();
            let index_b = PointIndex::new(&centres);
            let r_max_b = sb.iter().map(|s| s.1.radius_m).fold(0.0, f64::max);
            let pairs = match interfaces {
                Some((map, reach)) => {
                    let pts = map.get(&(a, b)).map(|v| v.as_slice()).unwrap_or(&[]);
                    let iface = PointIndex::new(pts);
                    bond_pairs(
                        &sa,
                        &sb,
                        &index_b,
                        r_max_b,
                        tolerance_m,
                        Some((&iface, pts)),
                        reach,
                    )
                }
                None => bond_pairs(&sa, &sb, &index_b, r_max_b, tolerance_m, None, 0.0),
            };
            (a, b, area, pairs)
        })
        .collect();
    let mut with = Vec::new();
    let mut lost = Vec::new();
    for (a, b, area, pairs) in results {
        if pairs.is_empty() {
            lost.push((a, b));
        } else {
            with.push(PackingBond {
                a,
                b,
                area_m2: area,
                sphere_pairs: pairs,
            });
        }
    }
    (with, lost)
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    p: &PackingParams,
    voxel_m: f64,
    spheres: &[Sphere],
    grains: Vec<GrainReport>,
    bond_count: usize,
    bonds: &[PackingBond],
    lost: &[(u32, u32)],
    t0: Instant,
) -> PackingReport {
    let n = grains.len();
    let smallest_vox = spheres
        .iter()
        .map(|s| s.radius_m / voxel_m)
        .fold(f64::INFINITY, f64::min);
    let shapes: Vec<&ShapeCounts> = grains.iter().filter_map(|g| g.shape.as_ref()).collect();
    let metrics = p.compute_metrics && !shapes.is_empty();
    let sum = |f: &dyn Fn(&ShapeCounts) -> f64| shapes.iter().map(|s| f(s)).sum::<f64>();
    let g_vox = sum(&|s| s.grain_vox);
    let g_area = sum(&|s| s.grain_area_m2);
    PackingReport {
        params: p.clone(),
        voxel_m,
        grain_count: n,
        medial_spheres: grains.iter().map(|g| g.medial_spheres).sum(),
        sphere_count: spheres.len(),
        spheres_per_grain_mean: if n > 0 {
            spheres.len() as f64 / n as f64
        } else {
            0.0
        },
        spheres_per_grain_max: grains.iter().map(|g| g.spheres).max().unwrap_or(0),
        smallest_radius_vox: smallest_vox,
        smallest_radius_um: smallest_vox * voxel_m * 1e6,
        volume_error: metrics.then(|| sum(&|s| s.missed_vox) / g_vox),
        symmetric_difference_error: metrics.then(|| sum(&|s| s.missed_vox + s.excess_vox) / g_vox),
        surface_error: metrics
            .then(|| sum(&|s| (s.union_area_m2 - s.grain_area_m2).abs()) / g_area),
        fragments: FragmentReport::default(),
        bond_count,
        bonds_with_pairs: bonds.len(),
        bond_coverage: if bond_count > 0 {
            bonds.len() as f64 / bond_count as f64
        } else {
            1.0
        },
        sphere_pairs: bonds.iter().map(|b| b.sphere_pairs.len()).sum(),
        lost_bonds: lost.to_vec(),
        disconnected_grains: grains
            .iter()
            .filter(|g| !g.connected)
            .map(|g| g.id)
            .collect(),
        bridging_spheres: grains.iter().map(|g| g.bridging_spheres).sum(),
        bridging_below_r_min: grains.iter().map(|g| g.bridging_below_r_min).sum(),
        lost_bonds_by_thinning: Vec::new(),
        bond_spheres_added: 0,
        runtime_s: t0.elapsed().as_secs_f64(),
        timings_s: PhaseTimings::default(),
        grains,
    }
}
