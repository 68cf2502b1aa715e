//! Sintered-grain microstructure with ground truth: placement, rasterisation, neck smoothing,
//! connectivity repair.
//!
//! Algorithm (all in voxel units, one ChaCha8 stream seeded with `seed`, stream 0):
//! 1. Draw a grain body (preset shape, random orientation, log-normal equivalent radius).
//! 2. Random sequential addition with attachment: draw a point `p` uniformly in the box (plus a
//!    margin of half a mean radius), take the placed grain `j` whose centre is nearest, and put the
//!    new grain on the ray from `j`'s centre towards `p` at the distance where the two bodies
//!    overlap with a neck of radius `ρ · min(h_i, h_j)` (`h` = extents along the ray, `ρ` =
//!    `neck_radius_ratio` ± 25 %): `d = √(h_j² − a²) + √(h_i² − a²)`, exact for spheres.
//!    Reject the placement if it overlaps the ice already placed by more than
//!    `max_overlap_fraction` of its volume, or not at all, and try again with the same body (so
//!    the accepted sizes follow the requested distribution; after every 200 failures of one body
//!    the overlap limit is relaxed ×1.25, up to 0.5). Body radii are scaled by the cube root of
//!    (Σ body voxels / union voxels) so far, so that the labelled grains — which share their
//!    overlaps — follow the requested size distribution. Stop when the ice voxel count reaches
//!    the target.
//! 3. Every voxel goes to the body of smallest gauge (see `shape`), so the separating surface
//!    of two overlapping bodies passes through their intersection rim: it is the neck.
//! 4. Optional smoothing: blur the ice indicator, re-threshold at the level that keeps exactly
//!    the target number of ice voxels (ties broken in raster order); new ice voxels go to the body
//!    of smallest gauge.
//! 5. Connectivity repair: each label keeps its largest 26-connected piece; other pieces join the
//!    adjacent grain they share most voxel contacts with; isolated pieces become new grains.
//!    Labels are then renumbered 1..=n in body order.

use std::collections::HashMap;

use ndarray::Array3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal};
use serde::{Deserialize, Serialize};
use snowpen_core::voxel::offset_voxel;
use snowpen_core::{Bond, Progress, Volume};

use crate::shape::{random_direction, GrainShape};
use crate::{blur::gaussian_blur, SynthError, ValidSynthParams};

/// One ground-truth grain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueGrain {
    /// Label in the label grid (1..=n).
    pub id: u32,
    /// Index (0-based, placement order) of the generated body this grain comes from; `None` for
    /// ice that no body claimed (smoothing fillets cut off from every grain).
    pub source_body: Option<u32>,
    /// Centre `[x, y, z]` \[m\] of the generating body (may lie outside the volume).
    pub nominal_center_m: [f64; 3],
    /// Equivalent-sphere radius \[m\] of the generating body before overlaps and clipping.
    pub nominal_equivalent_radius_m: f64,
    /// Number of voxels with this label.
    pub voxel_count: u64,
    /// Equivalent-sphere radius \[m\] of the labelled voxels, `(3 n δ³ / 4π)^(1/3)`.
    pub equivalent_radius_m: f64,
    /// Inclusive voxel bounding box, lower corner `(z, y, x)`.
    pub bbox_min_zyx: [usize; 3],
    /// Inclusive voxel bounding box, upper corner `(z, y, x)`.
    pub bbox_max_zyx: [usize; 3],
    /// True if the grain has a voxel on the border of the volume (it is cut).
    pub touches_boundary: bool,
}

/// What the generator did (for diagnostics and the docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerationReport {
    /// Requested number of ice voxels, `round(ice fraction × voxel count)`.
    pub target_ice_voxels: u64,
    /// Ice voxels when random sequential addition stopped (≥ target, overshoot < one grain).
    pub placed_ice_voxels: u64,
    /// Final number of ice voxels (= target when smoothing is on).
    pub ice_voxels: u64,
    /// Bodies placed.
    pub bodies_placed: u32,
    /// Placement attempts (accepted and rejected).
    pub placement_attempts: u64,
    /// Overlap limit in force at the end (larger than the parameter if placement stalled).
    pub final_max_overlap_fraction: f64,
    /// Disconnected pieces of a grain merged into a neighbouring grain.
    pub pieces_merged: u32,
    /// Isolated pieces that became grains of their own.
    pub pieces_relabelled: u32,
    /// Bodies left with no voxel (fully covered by others or smoothed away).
    pub bodies_lost: u32,
}

/// Ground truth of a synthetic sample.
#[derive(Debug, Clone)]
pub struct Microstructure {
    /// Ice mask (1 ice, 0 pore), same geometry as `labels`.
    pub ice: Volume<u8>,
    /// Grain labels: 0 pore, 1..=n grains; every ice voxel labelled; each grain one
    /// 26-connected component.
    pub labels: Volume<u32>,
    /// Grains, `grains[i].id == i + 1`.
    pub grains: Vec<TrueGrain>,
    /// True bonds: every pair of grains sharing a 26-neighbour interface (see [`crate::measure_bonds`]).
    pub bonds: Vec<Bond>,
    /// What the generator did.
    pub report: GenerationReport,
}

struct PlacedBody {
    center: [f64; 3],
    shape: GrainShape,
    equivalent_radius: f64,
}

/// Offsets `(dz, dy, dx)` of the 26 neighbours.
pub(crate) fn offsets26() -> Vec<[isize; 3]> {
    let mut v = Vec::with_capacity(26);
    for dz in -1..=1isize {
        for dy in -1..=1isize {
            for dx in -1..=1isize {
                if (dz, dy, dx) != (0, 0, 0) {
                    v.push([dz, dy, dx]);
                }
            }
        }
    }
    v
}

/// Generates the ice microstructure, grain labels and true bonds.
pub fn generate_microstructure(
    params: &ValidSynthParams,
    progress: &dyn Progress,
) -> Result<Microstructure, SynthError> {
    let [nz, ny, nx] = params.shape_zyx_vox;
    let n = nz * ny * nx;
    let dims = [nx as f64, ny as f64, nz as f64];
    let target = (params.ice_fraction() * n as f64).round() as u64;
    let r_mean = params.mean_grain_radius_vox();
    let margin = 0.5 * r_mean;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    rng.set_stream(0);

    let cv = params.grain_radius_cv;
    let sigma_ln = (1.0 + cv * cv).ln().sqrt();
    let radius_dist = LogNormal::new(r_mean.ln() - 0.5 * sigma_ln * sigma_ln, sigma_ln)
        .expect("checked: finite mean radius and cv");

    let mut best_s = vec![f32::INFINITY; n];
    let mut best_id = vec![0u32; n];
    let mut ice_count = 0u64;
    let mut bodies: Vec<PlacedBody> = Vec::new();
    let mut updates: Vec<(u32, f32)> = Vec::new();
    let mut max_overlap = params.max_overlap_fraction;
    let mut attempts = 0u64;
    let body_volume = 4.0 / 3.0 * std::f64::consts::PI * r_mean.powi(3);
    let expected_bodies = (target as f64 / body_volume).ceil() as u64 + 1;
    let max_attempts = 20_000 + 400 * expected_bodies;
    progress.begin("synth: placing grains", target);

    // Σ of the in-box voxel counts of the placed bodies: Σ / ice_count is the factor by which
    // the overlaps shrink the grains; radii are scaled by its cube root (running feedback) so that
    // the labelled grains, not the bodies, follow the requested size distribution.
    let mut body_voxels = 0u64;
    'bodies: while ice_count < target {
        let shrink = if ice_count > 0 {
            (body_voxels as f64 / ice_count as f64).cbrt()
        } else {
            1.0
        };
        let r = radius_dist
            .sample(&mut rng)
            .clamp((0.3 * r_mean).max(1.0), 3.0 * r_mean)
            * shrink;
        let shape = GrainShape::random(params.preset, r, &mut rng);
        // The same body is tried until it fits: discarding bodies that do not fit would bias
        // the size distribution towards small grains.
        let mut failures = 0u64;
        loop {
            if attempts >= max_attempts {
                break 'bodies;
            }
            attempts += 1;
            let center = if bodies.is_empty() {
                [0, 1, 2].map(|a| rng.gen::<f64>() * dims[a])
            } else {
                let p = [0, 1, 2].map(|a| rng.gen_range(-margin..dims[a] + margin));
                let j = nearest(&bodies, p);
                let cj = bodies[j].center;
                let mut u = [p[0] - cj[0], p[1] - cj[1], p[2] - cj[2]];
                let len = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
                if len < 1e-9 {
                    u = random_direction(&mut rng);
                } else {
                    u = u.map(|c| c / len);
                }
                let hj = bodies[j].shape.extent_along(u);
                let hi = shape.extent_along(u.map(|c| -c));
                let rho = (params.neck_radius_ratio * rng.gen_range(0.75..1.25)).min(0.95);
                let a = rho * hj.min(hi);
                let d = (hj * hj - a * a).sqrt() + (hi * hi - a * a).sqrt();
                [cj[0] + d * u[0], cj[1] + d * u[1], cj[2] + d * u[2]]
            };
            let fits = (0..3).all(|a| center[a] >= -margin && center[a] <= dims[a] + margin);
            let (inside, overlap) = if fits {
                evaluate(&shape, center, [nz, ny, nx], &best_s, &mut updates)
            } else {
                (0, 0)
            };
            let ok = inside > 0
                && (bodies.is_empty()
                    || (overlap > 0 && overlap as f64 <= max_overlap * inside as f64));
            if !ok {
                failures += 1;
                if failures.is_multiple_of(200) {
                    max_overlap = (max_overlap * 1.25).min(0.5);
                }
                continue;
            }
            let id = bodies.len() as u32 + 1;
            let before = ice_count;
            for &(idx, s) in &updates {
                let idx = idx as usize;
                if s <= 1.0 && best_s[idx] > 1.0 {
                    ice_count += 1;
                }
                best_s[idx] = s;
                best_id[idx] = id;
            }
            body_voxels += inside;
            progress.advance(ice_count.min(target) - before.min(target));
            bodies.push(PlacedBody {
                center,
                shape,
                equivalent_radius: r,
            });
            break;
        }
    }
    if ice_count < target {
        return Err(SynthError::DensityUnreachable {
            requested_kg_m3: params.density_kg_m3,
            reached_kg_m3: ice_count as f64 / n as f64 * snowpen_core::ICE_DENSITY_KG_M3,
            attempts,
        });
    }
    let placed_ice = ice_count;

    // Ice mask and preliminary labels (body index + 1; 0 = ice no body claims).
    let mut ice: Vec<bool>;
    if params.smoothing_sigma_vox > 0.0 {
        progress.begin("synth: smoothing necks", 0);
        let ind = Array3::from_shape_vec(
            (nz, ny, nx),
            best_s
                .iter()
                .map(|&s| if s <= 1.0 { 1.0f32 } else { 0.0 })
                .collect(),
        )
        .expect("shape matches");
        let blurred = gaussian_blur(&ind, params.smoothing_sigma_vox);
        let flat = blurred.as_slice().expect("contiguous");
        ice = threshold_keep_count(flat, target as usize);
    } else {
        ice = best_s.iter().map(|&s| s <= 1.0).collect();
    }
    let mut lab: Vec<u32> = (0..n)
        .map(|i| {
            if ice[i] && best_s[i].is_finite() {
                best_id[i]
            } else {
                0
            }
        })
        .collect();
    drop(best_s);
    drop(best_id);

    let repair = repair_connectivity(&mut lab, &ice, [nz, ny, nx], bodies.len() as u32);
    let ice_voxels = ice.iter().filter(|&&b| b).count() as u64;

    let voxel_m = params.voxel_m();
    let labels_arr = Array3::from_shape_vec((nz, ny, nx), lab).expect("shape matches");
    let ice_arr = Array3::from_shape_vec(
        (nz, ny, nx),
        std::mem::take(&mut ice).into_iter().map(u8::from).collect(),
    )
    .expect("shape matches");
    let labels = Volume::new(labels_arr, voxel_m)?;
    let ice_vol = Volume::new(ice_arr, voxel_m)?;

    let mut grains = grain_table(&labels, repair.n_labels);
    for g in &mut grains {
        let src = repair.source_body[(g.id - 1) as usize];
        g.source_body = src;
        if let Some(b) = src {
            let body = &bodies[b as usize];
            g.nominal_center_m = body.center.map(|c| c * voxel_m);
            g.nominal_equivalent_radius_m = body.equivalent_radius * voxel_m;
        }
    }
    let used_bodies: std::collections::BTreeSet<u32> =
        grains.iter().filter_map(|g| g.source_body).collect();
    progress.begin("synth: measuring bonds", 0);
    let bonds = crate::bonds::measure_bonds(&labels);
    Ok(Microstructure {
        ice: ice_vol,
        labels,
        grains,
        bonds,
        report: GenerationReport {
            target_ice_voxels: target,
            placed_ice_voxels: placed_ice,
            ice_voxels,
            bodies_placed: bodies.len() as u32,
            placement_attempts: attempts,
            final_max_overlap_fraction: max_overlap,
            pieces_merged: repair.merged,
            pieces_relabelled: repair.relabelled,
            bodies_lost: bodies.len() as u32 - used_bodies.len() as u32,
        },
    })
}

fn nearest(bodies: &[PlacedBody], p: [f64; 3]) -> usize {
    let mut best = (f64::INFINITY, 0usize);
    for (i, b) in bodies.iter().enumerate() {
        let d = (b.center[0] - p[0]).powi(2)
            + (b.center[1] - p[1]).powi(2)
            + (b.center[2] - p[2]).powi(2);
        if d < best.0 {
            best = (d, i);
        }
    }
    best.1
}

/// Evaluates a body's gauge over its bounding box inside the grid. Fills `updates` with the
/// voxels where it beats the current best gauge; returns (voxels inside the body, of which
/// already ice).
fn evaluate(
    shape: &GrainShape,
    center: [f64; 3],
    [nz, ny, nx]: [usize; 3],
    best_s: &[f32],
    updates: &mut Vec<(u32, f32)>,
) -> (u64, u64) {
    updates.clear();
    let range = |c: f64, h: f64, n: usize| -> (usize, usize) {
        let lo = (c - h - 0.5).floor().max(0.0) as usize;
        let hi = ((c + h - 0.5).ceil() + 1.0).clamp(0.0, n as f64) as usize;
        (lo.min(n), hi)
    };
    let h = shape.half_extent;
    let (x0, x1) = range(center[0], h[0], nx);
    let (y0, y1) = range(center[1], h[1], ny);
    let (z0, z1) = range(center[2], h[2], nz);
    let (mut inside, mut overlap) = (0u64, 0u64);
    for k in z0..z1 {
        let dz = k as f64 + 0.5 - center[2];
        for j in y0..y1 {
            let dy = j as f64 + 0.5 - center[1];
            let row = (k * ny + j) * nx;
            for i in x0..x1 {
                let dx = i as f64 + 0.5 - center[0];
                let s = shape.gauge([dx, dy, dz]) as f32;
                let idx = row + i;
                let old = best_s[idx];
                if s <= 1.0 {
                    inside += 1;
                    if old <= 1.0 {
                        overlap += 1;
                    }
                }
                if s < old {
                    updates.push((idx as u32, s));
                }
            }
        }
    }
    (inside, overlap)
}

/// Marks the `keep` largest values (ties broken in raster order) as true.
fn threshold_keep_count(values: &[f32], keep: usize) -> Vec<bool> {
    let n = values.len();
    if keep == 0 {
        return vec![false; n];
    }
    let mut sorted: Vec<f32> = values.to_vec();
    let (_, thr, _) = sorted.select_nth_unstable_by(n - keep, |a, b| a.total_cmp(b));
    let thr = *thr;
    drop(sorted);
    let above = values.iter().filter(|&&v| v > thr).count();
    let mut ties = keep - above;
    values
        .iter()
        .map(|&v| {
            if v > thr {
                true
            } else if v == thr && ties > 0 {
                ties -= 1;
                true
            } else {
                false
            }
        })
        .collect()
}

struct Repair {
    n_labels: u32,
    /// Source body per final label (index label − 1).
    source_body: Vec<Option<u32>>,
    merged: u32,
    relabelled: u32,
}

/// Makes every label one 26-connected component and labels every ice voxel; renumbers labels
/// 1..=n (bodies in placement order, then new grains in raster order of their first voxel).
fn repair_connectivity(
    lab: &mut [u32],
    ice: &[bool],
    [nz, ny, nx]: [usize; 3],
    n_bodies: u32,
) -> Repair {
    let n = lab.len();
    const NONE: u32 = u32::MAX;
    let offs = offsets26();
    // 1. Pieces: 26-connected sets of ice voxels with equal preliminary label.
    let mut piece = vec![NONE; n];
    let mut piece_label: Vec<u32> = Vec::new();
    let mut piece_size: Vec<u64> = Vec::new();
    let mut stack: Vec<usize> = Vec::new();
    for start in 0..n {
        if !ice[start] || piece[start] != NONE {
            continue;
        }
        let pid = piece_label.len() as u32;
        let l = lab[start];
        piece[start] = pid;
        stack.push(start);
        let mut size = 0u64;
        while let Some(p) = stack.pop() {
            size += 1;
            let (k, j, i) = (p / (ny * nx), (p / nx) % ny, p % nx);
            for o in &offs {
                let Some([kk, jj, ii]) = offset_voxel((nz, ny, nx), [k, j, i], *o) else {
                    continue;
                };
                let q = (kk * ny + jj) * nx + ii;
                if ice[q] && piece[q] == NONE && lab[q] == l {
                    piece[q] = pid;
                    stack.push(q);
                }
            }
        }
        piece_label.push(l);
        piece_size.push(size);
    }
    let np = piece_label.len();
    // 2. Main piece of each body label: the largest (first in raster order on ties).
    let mut main_of: HashMap<u32, u32> = HashMap::new();
    for p in 0..np {
        let l = piece_label[p];
        if l == 0 {
            continue;
        }
        match main_of.get(&l) {
            Some(&m) if piece_size[m as usize] >= piece_size[p] => {}
            _ => {
                main_of.insert(l, p as u32);
            }
        }
    }
    let mut final_label: Vec<u32> = vec![0; np];
    let mut resolved = vec![false; np];
    for (&l, &m) in &main_of {
        final_label[m as usize] = l;
        resolved[m as usize] = true;
    }
    let orphans: Vec<usize> = (0..np).filter(|&p| !resolved[p]).collect();
    let mut merged = 0u32;
    let mut relabelled = 0u32;
    if !orphans.is_empty() {
        // 3. Contacts (26-neighbour voxel pairs) between an orphan piece and any other piece.
        let is_orphan: Vec<bool> = resolved.iter().map(|r| !r).collect();
        let mut contacts: HashMap<(u32, u32), u64> = HashMap::new();
        for p in 0..n {
            if !ice[p] {
                continue;
            }
            let a = piece[p];
            if !is_orphan[a as usize] {
                continue;
            }
            let (k, j, i) = (p / (ny * nx), (p / nx) % ny, p % nx);
            for o in &offs {
                let Some([kk, jj, ii]) = offset_voxel((nz, ny, nx), [k, j, i], *o) else {
                    continue;
                };
                let q = (kk * ny + jj) * nx + ii;
                if !ice[q] {
                    continue;
                }
                let b = piece[q];
                if a != b {
                    *contacts.entry((a, b)).or_insert(0) += 1;
                }
            }
        }
        let mut adj: HashMap<u32, Vec<(u32, u64)>> = HashMap::new();
        for (&(a, b), &c) in &contacts {
            adj.entry(a).or_default().push((b, c));
        }
        for v in adj.values_mut() {
            v.sort_unstable();
        }
        // 4. Attach orphans to resolved neighbours until nothing changes (piece-id order).
        loop {
            let mut changed = false;
            for &p in &orphans {
                if resolved[p] {
                    continue;
                }
                let Some(nb) = adj.get(&(p as u32)) else {
                    continue;
                };
                let mut per_label: Vec<(u32, u64)> = Vec::new();
                for &(q, c) in nb {
                    if resolved[q as usize] {
                        let l = final_label[q as usize];
                        match per_label.iter_mut().find(|e| e.0 == l) {
                            Some(e) => e.1 += c,
                            None => per_label.push((l, c)),
                        }
                    }
                }
                // Most contacts; ties → smallest label.
                if let Some(&(l, _)) = per_label
                    .iter()
                    .max_by(|x, y| x.1.cmp(&y.1).then(y.0.cmp(&x.0)))
                {
                    final_label[p] = l;
                    resolved[p] = true;
                    merged += 1;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        // 5. Remaining groups of orphans touch no grain: each group becomes a new grain.
        let mut next = n_bodies + 1;
        for &p in &orphans {
            if resolved[p] {
                continue;
            }
            let l = next;
            next += 1;
            relabelled += 1;
            let mut st = vec![p];
            resolved[p] = true;
            final_label[p] = l;
            while let Some(q) = st.pop() {
                if let Some(nb) = adj.get(&(q as u32)) {
                    for &(r, _) in nb {
                        if !resolved[r as usize] {
                            resolved[r as usize] = true;
                            final_label[r as usize] = l;
                            st.push(r as usize);
                        }
                    }
                }
            }
        }
    }
    // 6. Renumber used labels in increasing order.
    let max_label = final_label.iter().copied().max().unwrap_or(0) as usize;
    let mut used = vec![false; max_label + 1];
    for &l in &final_label {
        used[l as usize] = true;
    }
    let mut remap = vec![0u32; max_label + 1];
    let mut source_body = Vec::new();
    let mut count = 0u32;
    // Source body of a new label: the preliminary label of its first piece.
    let mut first_piece_label: HashMap<u32, u32> = HashMap::new();
    for p in 0..np {
        first_piece_label
            .entry(final_label[p])
            .or_insert(piece_label[p]);
    }
    for l in 1..=max_label {
        if used[l] {
            count += 1;
            remap[l] = count;
            let src = if l as u32 <= n_bodies {
                Some(l as u32 - 1)
            } else {
                match first_piece_label.get(&(l as u32)) {
                    Some(&pl) if pl > 0 => Some(pl - 1),
                    _ => None,
                }
            };
            source_body.push(src);
        }
    }
    for p in 0..n {
        lab[p] = if ice[p] {
            remap[final_label[piece[p] as usize] as usize]
        } else {
            0
        };
    }
    Repair {
        n_labels: count,
        source_body,
        merged,
        relabelled,
    }
}

/// Per-label voxel count, bounding box and boundary flag.
fn grain_table(labels: &Volume<u32>, n_labels: u32) -> Vec<TrueGrain> {
    let [nz, ny, nx] = labels.shape();
    let voxel_m = labels.voxel_size_m[0];
    let mut g: Vec<TrueGrain> = (1..=n_labels)
        .map(|id| TrueGrain {
            id,
            source_body: None,
            nominal_center_m: [f64::NAN; 3],
            nominal_equivalent_radius_m: f64::NAN,
            voxel_count: 0,
            equivalent_radius_m: 0.0,
            bbox_min_zyx: [usize::MAX; 3],
            bbox_max_zyx: [0; 3],
            touches_boundary: false,
        })
        .collect();
    for ((k, j, i), &l) in labels.data.indexed_iter() {
        if l == 0 {
            continue;
        }
        let t = &mut g[(l - 1) as usize];
        t.voxel_count += 1;
        let c = [k, j, i];
        for (a, &ca) in c.iter().enumerate() {
            t.bbox_min_zyx[a] = t.bbox_min_zyx[a].min(ca);
            t.bbox_max_zyx[a] = t.bbox_max_zyx[a].max(ca);
        }
        if k == 0 || j == 0 || i == 0 || k + 1 == nz || j + 1 == ny || i + 1 == nx {
            t.touches_boundary = true;
        }
    }
    for t in &mut g {
        t.equivalent_radius_m =
            (3.0 * t.voxel_count as f64 / (4.0 * std::f64::consts::PI)).cbrt() * voxel_m;
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_keeps_exact_count_with_ties() {
        let v = [0.5f32, 0.2, 0.5, 0.9, 0.5, 0.1];
        let m = threshold_keep_count(&v, 3);
        assert_eq!(m, vec![true, false, true, true, false, false]);
        assert_eq!(threshold_keep_count(&v, 0), vec![false; 6]);
        assert_eq!(threshold_keep_count(&v, 6), vec![true; 6]);
    }

    #[test]
    fn repair_splits_and_merges_pieces() {
        // 1×1×7 line: label 1 at x = 0,1 and 5; label 2 at x = 3; ice everywhere but x = 2 and x = 6;
        // voxel 4 is unclaimed ice (label 0).
        let ice = vec![true, true, false, true, true, true, false];
        let mut lab = vec![1, 1, 0, 2, 0, 1, 0];
        let r = repair_connectivity(&mut lab, &ice, [1, 1, 7], 2);
        // Voxels 3, 4, 5 are one component: the label-0 voxel and the stray label-1 voxel join 2.
        assert_eq!(lab, vec![1, 1, 0, 2, 2, 2, 0]);
        assert_eq!(r.n_labels, 2);
        assert_eq!(r.merged, 2);
        assert_eq!(r.relabelled, 0);
    }

    #[test]
    fn repair_gives_isolated_unclaimed_ice_a_new_label() {
        let ice = vec![true, false, true];
        let mut lab = vec![3, 0, 0];
        let r = repair_connectivity(&mut lab, &ice, [1, 1, 3], 3);
        assert_eq!(lab, vec![1, 0, 2]);
        assert_eq!(r.source_body, vec![Some(2), None]);
        assert_eq!(r.relabelled, 1);
    }
}
