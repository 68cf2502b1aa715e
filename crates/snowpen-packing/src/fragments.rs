//! Fragments: grains too small for the packing's resolution, merged into the grain they are
//! bonded to (or dropped when unbonded) before the spheres are placed.
//!
//! A grain of a few voxels (a crumb at a cut face, a speck the segmentation left) becomes a
//! clump of tiny mass whose contacts set the DEM's critical time step, although it carries no
//! load that matters. A grain is a *fragment* when its voxel count is below the threshold
//! ([`crate::PackingParams::min_grain_volume_vox`]; default: the volume of a ball of radius
//! R_min, the smallest grain that can hold one sphere the packing resolves).
//!
//! Rule, repeated until nothing changes: every group of grains whose voxels are fewer than the
//! threshold and that is bonded outside itself joins the group across its bond of largest total
//! area (ties: the larger group, then the lower id). A group takes the id of its largest member
//! (ties: the lower id); its mass, centre of mass and inertia are those of the union of its
//! voxels (parallel-axis sums of the members' exact voxel tensors) and its bonds with a given
//! neighbour merge into one bond (areas added; centroid and normal area-weighted). A group that
//! is still below the threshold and has no bond left is dropped: its voxels leave the ice. Every
//! merge and drop is listed in the report with the ice volume it moved.

use crate::rigid::principal;
use serde::{Deserialize, Serialize};
use snowpen_core::{Bond, GrainProps, Volume, VolumeView};
use std::borrow::Cow;
use std::collections::BTreeMap;

/// A fragment merged into another grain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MergedFragment {
    /// Grain id of the fragment.
    pub id: u32,
    /// Grain id it became part of.
    pub into: u32,
    /// Its voxels.
    pub voxel_count: u64,
}

/// A fragment dropped (no bond to anything).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroppedFragment {
    /// Grain id.
    pub id: u32,
    /// Its voxels (removed from the ice).
    pub voxel_count: u64,
}

/// What the fragment rule did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct FragmentReport {
    /// Threshold used [voxels]: grains with fewer voxels are fragments (0 = rule off).
    pub threshold_vox: f64,
    /// Fragments merged, by id.
    pub merged: Vec<MergedFragment>,
    /// Ice volume merged into other grains [m³].
    pub merged_volume_m3: f64,
    /// Fragments dropped, by id.
    pub dropped: Vec<DroppedFragment>,
    /// Ice volume dropped [m³].
    pub dropped_volume_m3: f64,
}

/// The grains after the rule: labels, grain table and bonds (borrowed when nothing changed).
pub struct Defragmented<'a> {
    /// Label grid with fragments relabelled (or cleared); `None` when nothing changed (the
    /// input grid holds).
    pub labels: Option<Volume<u32>>,
    /// Grain table, by id.
    pub grains: Cow<'a, [GrainProps]>,
    /// Bonds (`a < b`).
    pub bonds: Cow<'a, [Bond]>,
    /// What was done.
    pub report: FragmentReport,
}

/// Union–find over grain indices.
struct Groups {
    parent: Vec<usize>,
}

impl Groups {
    fn root(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }
}

/// Applies the fragment rule (module docs). `grains` sorted by id, ids unique; bonds refer to
/// them (checked by the caller).
pub fn defragment<'a>(
    labels: &VolumeView<'_, u32>,
    grains: &'a [GrainProps],
    bonds: &'a [Bond],
    threshold_vox: f64,
) -> Defragmented<'a> {
    let unchanged = |report| Defragmented {
        labels: None,
        grains: Cow::Borrowed(grains),
        bonds: Cow::Borrowed(bonds),
        report,
    };
    let mut report = FragmentReport {
        threshold_vox,
        ..FragmentReport::default()
    };
    let small = |voxels: u64| (voxels as f64) < threshold_vox;
    if !grains.iter().any(|g| small(g.voxel_count)) {
        return unchanged(report);
    }
    let index: BTreeMap<u32, usize> = grains.iter().enumerate().map(|(k, g)| (g.id, k)).collect();
    let n = grains.len();
    let mut groups = Groups {
        parent: (0..n).collect(),
    };
    let mut voxels: Vec<u64> = grains.iter().map(|g| g.voxel_count).collect();
    // Representative (largest member, ties lower id) of each root.
    let mut head: Vec<usize> = (0..n).collect();
    loop {
        // Total bond area from each small group to each other group.
        let mut area: BTreeMap<(usize, usize), f64> = BTreeMap::new();
        for b in bonds {
            let (ra, rb) = (groups.root(index[&b.a]), groups.root(index[&b.b]));
            if ra == rb {
                continue;
            }
            for (from, to) in [(ra, rb), (rb, ra)] {
                if small(voxels[from]) {
                    *area.entry((from, to)).or_default() += b.area_m2;
                }
            }
        }
        // Each small group's partner: largest area, then larger group, then lower id.
        let mut partner: BTreeMap<usize, (usize, f64)> = BTreeMap::new();
        for (&(from, to), &a) in &area {
            let better = match partner.get(&from) {
                None => true,
                Some(&(best, best_area)) => a
                    .total_cmp(&best_area)
                    .then(voxels[to].cmp(&voxels[best]))
                    .then(grains[head[best]].id.cmp(&grains[head[to]].id))
                    .is_gt(),
            };
            if better {
                partner.insert(from, (to, a));
            }
        }
        if partner.is_empty() {
            break;
        }
        for (from, (to, _)) in partner {
            let (ra, rb) = (groups.root(from), groups.root(to));
            if ra == rb {
                continue;
            }
            let (ha, hb) = (head[ra], head[rb]);
            let a_leads = (grains[ha].voxel_count, std::cmp::Reverse(grains[ha].id))
                > (grains[hb].voxel_count, std::cmp::Reverse(grains[hb].id));
            let (keep, gone) = if a_leads { (ra, rb) } else { (rb, ra) };
            groups.parent[gone] = keep;
            voxels[keep] += voxels[gone];
            head[keep] = if a_leads { ha } else { hb };
        }
    }

    // New id of every grain (0 = dropped), the merged grain table and the report.
    let voxel_m3: f64 = labels.voxel_size_m.iter().product();
    let mut new_id = vec![0u32; n];
    let mut members: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for k in 0..n {
        let r = groups.root(k);
        members.entry(r).or_default().push(k);
    }
    let mut bonded = vec![false; n];
    for b in bonds {
        let (ra, rb) = (groups.root(index[&b.a]), groups.root(index[&b.b]));
        if ra != rb {
            (bonded[ra], bonded[rb]) = (true, true);
        }
    }
    let mut merged_grains = Vec::new();
    for (r, list) in &members {
        let lead = head[*r];
        if small(voxels[*r]) && !bonded[*r] {
            for &k in list {
                report.dropped.push(DroppedFragment {
                    id: grains[k].id,
                    voxel_count: grains[k].voxel_count,
                });
                report.dropped_volume_m3 += grains[k].voxel_count as f64 * voxel_m3;
            }
            continue;
        }
        for &k in list {
            new_id[k] = grains[lead].id;
            if k != lead {
                report.merged.push(MergedFragment {
                    id: grains[k].id,
                    into: grains[lead].id,
                    voxel_count: grains[k].voxel_count,
                });
                report.merged_volume_m3 += grains[k].voxel_count as f64 * voxel_m3;
            }
        }
        merged_grains.push(union_props(grains, list, lead));
    }
    report.merged.sort_by_key(|m| m.id);
    report.dropped.sort_by_key(|d| d.id);
    merged_grains.sort_by_key(|g| g.id);

    // Labels: old id → new id (0 for dropped).
    let max_id = grains.last().map(|g| g.id).unwrap_or(0) as usize;
    let mut map: Vec<u32> = (0..=max_id as u32).collect();
    for (k, g) in grains.iter().enumerate() {
        map[g.id as usize] = new_id[k];
    }
    let relabelled = labels
        .map_like(labels.data.mapv(|l| match map.get(l as usize) {
            Some(&m) => m,
            None => l,
        }))
        .expect("same shape");

    // Bonds between the new grains, one per pair.
    let mut merged_bonds: BTreeMap<(u32, u32), Vec<Bond>> = BTreeMap::new();
    for b in bonds {
        let (na, nb) = (map[b.a as usize], map[b.b as usize]);
        if na == nb || na == 0 || nb == 0 {
            continue;
        }
        let mut b = b.clone();
        if na > nb {
            b.normal = b.normal.map(|x| -x);
        }
        (b.a, b.b) = (na.min(nb), na.max(nb));
        merged_bonds.entry((b.a, b.b)).or_default().push(b);
    }
    let bonds_out = merged_bonds.into_values().map(merge_bonds).collect();
    Defragmented {
        labels: Some(relabelled),
        grains: Cow::Owned(merged_grains),
        bonds: Cow::Owned(bonds_out),
        report,
    }
}

/// Rigid-body properties of the union of `list`'s grains, with `lead`'s id.
fn union_props(grains: &[GrainProps], list: &[usize], lead: usize) -> GrainProps {
    if list.len() == 1 {
        return grains[lead].clone();
    }
    let mass: f64 = list.iter().map(|&k| grains[k].mass_kg).sum();
    let mut com = [0.0; 3];
    for &k in list {
        for (a, c) in com.iter_mut().enumerate() {
            *c += grains[k].mass_kg * grains[k].center_of_mass_m[a] / mass;
        }
    }
    let mut inertia = [[0.0; 3]; 3];
    for &k in list {
        let g = &grains[k];
        let d: Vec<f64> = (0..3).map(|a| g.center_of_mass_m[a] - com[a]).collect();
        let d2: f64 = d.iter().map(|x| x * x).sum();
        for r in 0..3 {
            for c in 0..3 {
                let delta = if r == c { 1.0 } else { 0.0 };
                inertia[r][c] += g.inertia_kg_m2[r][c] + g.mass_kg * (d2 * delta - d[r] * d[c]);
            }
        }
    }
    let (principal_moments_kg_m2, principal_axes) = principal(&inertia);
    GrainProps {
        id: grains[lead].id,
        voxel_count: list.iter().map(|&k| grains[k].voxel_count).sum(),
        volume_m3: list.iter().map(|&k| grains[k].volume_m3).sum(),
        mass_kg: mass,
        center_of_mass_m: com,
        inertia_kg_m2: inertia,
        principal_moments_kg_m2,
        principal_axes,
        max_inscribed_radius_m: list
            .iter()
            .map(|&k| grains[k].max_inscribed_radius_m)
            .fold(0.0, f64::max),
        touches_boundary: list.iter().any(|&k| grains[k].touches_boundary),
    }
}

/// One bond from several between the same two grains: areas added, centroid and normal
/// area-weighted, the widest neck.
fn merge_bonds(list: Vec<Bond>) -> Bond {
    if list.len() == 1 {
        return list.into_iter().next().expect("one bond");
    }
    let area: f64 = list.iter().map(|b| b.area_m2).sum();
    let weight = |b: &Bond| {
        if area > 0.0 {
            b.area_m2 / area
        } else {
            1.0 / list.len() as f64
        }
    };
    let mut centroid = [0.0; 3];
    let mut normal = [0.0; 3];
    for b in &list {
        for a in 0..3 {
            centroid[a] += weight(b) * b.centroid_m[a];
            normal[a] += weight(b) * b.normal[a];
        }
    }
    let norm = normal.iter().map(|x| x * x).sum::<f64>().sqrt();
    if norm > 0.0 {
        normal = normal.map(|x| x / norm);
    }
    Bond {
        a: list[0].a,
        b: list[0].b,
        area_m2: area,
        centroid_m: centroid,
        normal,
        neck_radius_m: list.iter().map(|b| b.neck_radius_m).fold(0.0, f64::max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rigid::grain_props_from_labels;
    use ndarray::{s, Array3};

    fn bond(a: u32, b: u32, area_m2: f64, centroid_m: [f64; 3], normal: [f64; 3]) -> Bond {
        Bond {
            a,
            b,
            area_m2,
            centroid_m,
            normal,
            neck_radius_m: area_m2.sqrt(),
        }
    }

    /// Grain 1: a 6³ block; 2: a 2-voxel crumb on it; 4: a 1-voxel crumb on 2 only; 3: an
    /// isolated voxel; 5: a 4×6×6 block beside 1, bonded to 1 and (less) to 2.
    fn scene() -> (Volume<u32>, Vec<GrainProps>, Vec<Bond>) {
        let mut d = Array3::<u32>::zeros((12, 12, 16));
        d.slice_mut(s![1..7, 1..7, 1..7]).fill(1);
        d.slice_mut(s![7..8, 3..4, 3..5]).fill(2);
        d[[8, 3, 3]] = 4;
        d[[10, 10, 14]] = 3;
        d.slice_mut(s![1..7, 1..7, 7..11]).fill(5);
        let labels = Volume::new(d, 1e-5).unwrap();
        let grains = grain_props_from_labels(&labels).unwrap();
        let bonds = vec![
            bond(1, 2, 2e-10, [3.5e-5, 3.5e-5, 7e-5], [0.0, 0.0, 1.0]),
            bond(1, 5, 36e-10, [7e-5, 4e-5, 4e-5], [1.0, 0.0, 0.0]),
            bond(2, 4, 1e-10, [3.5e-5, 3.5e-5, 8e-5], [0.0, 0.0, 1.0]),
            bond(2, 5, 0.5e-10, [7e-5, 3.5e-5, 7.5e-5], [1.0, 0.0, 0.0]),
        ];
        (labels, grains, bonds)
    }

    #[test]
    fn crumbs_join_their_bonded_grain_with_the_union_s_exact_rigid_body() {
        let (labels, grains, bonds) = scene();
        let out = defragment(&labels.view(), &grains, &bonds, 10.0);
        // 2 joins 1 (its largest bond); 4 joins 2, hence 1; 3 has no bond and leaves.
        let merged: Vec<(u32, u32)> = out.report.merged.iter().map(|m| (m.id, m.into)).collect();
        assert_eq!(merged, vec![(2, 1), (4, 1)]);
        assert_eq!(
            out.report.dropped.iter().map(|d| d.id).collect::<Vec<_>>(),
            vec![3]
        );
        assert!((out.report.merged_volume_m3 - 3e-15).abs() < 1e-27);
        assert!((out.report.dropped_volume_m3 - 1e-15).abs() < 1e-27);
        // The merged grain equals the rigid body of the union of its voxels, computed from
        // the relabelled grid by brute force.
        let truth = grain_props_from_labels(out.labels.as_ref().unwrap()).unwrap();
        assert_eq!(truth.iter().map(|g| g.id).collect::<Vec<_>>(), vec![1, 5]);
        assert_eq!(out.grains.len(), 2);
        for (g, t) in out.grains.iter().zip(&truth) {
            assert_eq!(g.id, t.id);
            assert_eq!(g.voxel_count, t.voxel_count);
            assert!((g.mass_kg - t.mass_kg).abs() < 1e-12 * t.mass_kg);
            for a in 0..3 {
                assert!((g.center_of_mass_m[a] - t.center_of_mass_m[a]).abs() < 1e-15);
                assert!(
                    (g.principal_moments_kg_m2[a] - t.principal_moments_kg_m2[a]).abs()
                        < 1e-9 * t.principal_moments_kg_m2[2]
                );
                for b in 0..3 {
                    assert!(
                        (g.inertia_kg_m2[a][b] - t.inertia_kg_m2[a][b]).abs()
                            < 1e-9 * t.principal_moments_kg_m2[2]
                    );
                }
            }
        }
        let relabelled = &out.labels.as_ref().unwrap().data;
        assert_eq!(relabelled.iter().filter(|&&l| l == 1).count(), 219);
        assert_eq!(relabelled.iter().filter(|&&l| l == 3).count(), 0);
        // One bond 1–5 left, the sum of 1–5 and the crumb's 2–5, area-weighted.
        assert_eq!(out.bonds.len(), 1);
        let b = &out.bonds[0];
        assert_eq!((b.a, b.b), (1, 5));
        assert!((b.area_m2 - 36.5e-10).abs() < 1e-22);
        let cz = (36.0 * 4e-5 + 0.5 * 7.5e-5) / 36.5;
        assert!((b.centroid_m[2] - cz).abs() < 1e-18);
        assert_eq!(b.normal, [1.0, 0.0, 0.0]);
    }

    #[test]
    fn nothing_below_the_threshold_leaves_the_inputs_untouched() {
        let (labels, grains, bonds) = scene();
        let out = defragment(&labels.view(), &grains, &bonds, 1.0);
        assert!(out.labels.is_none());
        assert!(out.report.merged.is_empty() && out.report.dropped.is_empty());
        assert_eq!(&*out.grains, &grains[..]);
        let off = defragment(&labels.view(), &grains, &bonds, 0.0);
        assert_eq!(&*off.bonds, &bonds[..]);
    }

    #[test]
    fn a_bonded_group_of_crumbs_is_kept_once_it_is_large_enough() {
        // Two 3-voxel crumbs bonded only to each other: together 6 ≥ 5, kept as one grain
        // under the lower id (equal sizes).
        let mut d = Array3::<u32>::zeros((4, 4, 8));
        d.slice_mut(s![1..2, 1..2, 1..4]).fill(7);
        d.slice_mut(s![1..2, 1..2, 4..7]).fill(9);
        let labels = Volume::new(d, 1e-5).unwrap();
        let grains = grain_props_from_labels(&labels).unwrap();
        let bonds = vec![bond(7, 9, 1e-10, [4e-5, 1.5e-5, 1.5e-5], [1.0, 0.0, 0.0])];
        let out = defragment(&labels.view(), &grains, &bonds, 5.0);
        assert_eq!(out.grains.len(), 1);
        assert_eq!(out.grains[0].id, 7);
        assert_eq!(out.grains[0].voxel_count, 6);
        assert!(out.bonds.is_empty() && out.report.dropped.is_empty());
        // Below 7 voxels together, they are dropped as one unbonded crumb.
        let out = defragment(&labels.view(), &grains, &bonds, 7.0);
        assert!(out.grains.is_empty());
        assert_eq!(out.report.dropped.len(), 2);
        assert!(out.labels.unwrap().data.iter().all(|&l| l == 0));
    }
}
