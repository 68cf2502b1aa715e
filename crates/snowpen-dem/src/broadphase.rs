//! Broad phase: a uniform cell grid (counting sort of spheres by cell) producing Verlet
//! candidate lists, and the merge of new candidates with the persistent contact list.

use rayon::prelude::*;

use crate::geometry::{Probe, Wall};
use crate::periodic::{Imager, PeriodicCell};
use crate::state::{ContactList, ContactOutput, ContactState, FLAG_ACTIVE, V3};

/// Spheres per parallel work item in the candidate search.
const CHUNK: usize = 1024;

/// Reusable cell grid (optionally periodic along x and y, see [`crate::PeriodicCell`]).
#[derive(Debug, Default, Clone)]
pub struct CellGrid {
    origin: V3,
    /// Cell edge per axis [m] (= the requested size along non-periodic axes, period / cells
    /// along periodic ones).
    edge_m: [f64; 3],
    dims: [usize; 3],
    periodic: [bool; 2],
    image: Imager,
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
    cell_of: Vec<u32>,
}

impl CellGrid {
    #[inline]
    fn cell_coords(&self, x: &V3) -> [usize; 3] {
        cell_coords_of(x, &self.origin, &self.edge_m, &self.dims, &self.periodic)
    }

    /// Bin the spheres into cells of edge ≥ `min_cell_m` (no periodic cell).
    pub fn build(&mut self, pos: &[V3], min_cell_m: f64) {
        self.build_periodic(pos, min_cell_m, None);
    }

    /// Bin the spheres into cells of edge ≥ `min_cell_m`; with a periodic cell the x and y
    /// cells tile the period (cell index = floor(x / edge) modulo the cells per period, so
    /// unwrapped positions are fine). The caller ensures the period exceeds 2 × `min_cell_m`
    /// (the [`crate::Solver`] refuses a smaller cell) so the minimum image is unique.
    pub fn build_periodic(&mut self, pos: &[V3], min_cell_m: f64, cell: Option<&PeriodicCell>) {
        let n = pos.len();
        let mut lo = V3::repeat(f64::INFINITY);
        let mut hi = V3::repeat(f64::NEG_INFINITY);
        for x in pos {
            lo = lo.inf(x);
            hi = hi.sup(x);
        }
        if n == 0 {
            lo = V3::zeros();
            hi = V3::zeros();
        }
        let periodic = [cell.is_some(), cell.is_some()];
        let mut size = min_cell_m.max(1e-300);
        let ext = hi - lo;
        // Cap the number of cells at ~2 per sphere (sparse or exploded scenes).
        loop {
            let d: Vec<usize> = (0..3)
                .map(|a| match cell {
                    // A hair of margin: a pair closer than `min_cell_m` never lands two
                    // cells apart through the rounding of x / edge.
                    Some(c) if a < 2 => {
                        ((c.length_m[a] / (size * (1.0 + 1e-9))).floor() as usize).max(1)
                    }
                    _ => ((ext[a] / size).floor() as usize + 1).max(1),
                })
                .collect();
            let total = d[0] as f64 * d[1] as f64 * d[2] as f64;
            if total <= (2 * n + 64) as f64 {
                self.dims = [d[0], d[1], d[2]];
                break;
            }
            size *= 1.25;
        }
        self.origin = lo;
        self.edge_m = [size; 3];
        if let Some(c) = cell {
            for a in 0..2 {
                self.origin[a] = 0.0;
                self.edge_m[a] = c.length_m[a] / self.dims[a] as f64;
            }
        }
        self.periodic = periodic;
        self.image = Imager::from(cell);
        let ncell = self.dims[0] * self.dims[1] * self.dims[2];
        self.cell_of.resize(n, 0);
        let (dims, origin, edge) = (self.dims, self.origin, self.edge_m);
        self.cell_of.par_iter_mut().zip(pos).for_each(|(c, x)| {
            let k = cell_coords_of(x, &origin, &edge, &dims, &periodic);
            *c = ((k[2] * dims[1] + k[1]) * dims[0] + k[0]) as u32;
        });
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        for &c in &self.cell_of {
            self.cell_start[c as usize + 1] += 1;
        }
        for k in 0..ncell {
            self.cell_start[k + 1] += self.cell_start[k];
        }
        self.sorted.resize(n, 0);
        let mut fill = self.cell_start.clone();
        for (s, &c) in self.cell_of.iter().enumerate() {
            self.sorted[fill[c as usize] as usize] = s as u32;
            fill[c as usize] += 1;
        }
    }

    /// Candidate pairs (i < j, different clumps, |x_i − x_j| < r_i + r_j + skin, minimum image
    /// with a periodic cell), sorted.
    pub fn candidate_pairs(
        &self,
        pos: &[V3],
        radius: &[f64],
        clump: &[u32],
        skin_m: f64,
        out: &mut Vec<(u32, u32)>,
    ) {
        let n = pos.len();
        // Neighbour cell offsets per axis: −1, 0, 1, each distinct cell once (a periodic axis
        // with 1 or 2 cells has fewer distinct neighbours).
        let offsets = |a: usize| -> &'static [i64] {
            if a < 2 && self.periodic[a] {
                match self.dims[a] {
                    1 => &[0],
                    2 => &[0, 1],
                    _ => &[-1, 0, 1],
                }
            } else {
                &[-1, 0, 1]
            }
        };
        let (ox, oy, oz) = (offsets(0), offsets(1), offsets(2));
        let img = self.image;
        let chunks: Vec<Vec<(u32, u32)>> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|ch| {
                let mut v = Vec::new();
                let mut row: Vec<u32> = Vec::new();
                for i in ch * CHUNK..((ch + 1) * CHUNK).min(n) {
                    row.clear();
                    let xi = pos[i];
                    let c = self.cell_coords(&xi);
                    let wrap = |a: usize, o: i64| -> Option<usize> {
                        let k = c[a] as i64 + o;
                        let d = self.dims[a] as i64;
                        if a < 2 && self.periodic[a] {
                            Some(k.rem_euclid(d) as usize)
                        } else if k < 0 || k >= d {
                            None
                        } else {
                            Some(k as usize)
                        }
                    };
                    for &dz in oz {
                        let Some(z) = wrap(2, dz) else { continue };
                        for &dy in oy {
                            let Some(y) = wrap(1, dy) else { continue };
                            for &dx in ox {
                                let Some(x) = wrap(0, dx) else { continue };
                                let cell = (z * self.dims[1] + y) * self.dims[0] + x;
                                let (a, b) = (self.cell_start[cell], self.cell_start[cell + 1]);
                                for &j in &self.sorted[a as usize..b as usize] {
                                    let j = j as usize;
                                    if j <= i || clump[j] == clump[i] {
                                        continue;
                                    }
                                    let cut = radius[i] + radius[j] + skin_m;
                                    if img.delta(pos[j] - xi).norm_squared() < cut * cut {
                                        row.push(j as u32);
                                    }
                                }
                            }
                        }
                    }
                    row.sort_unstable();
                    v.extend(row.iter().map(|&j| (i as u32, j)));
                }
                v
            })
            .collect();
        out.clear();
        for c in chunks {
            out.extend_from_slice(&c);
        }
    }
}

#[inline]
fn cell_coords_of(
    x: &V3,
    origin: &V3,
    edge: &[f64; 3],
    dims: &[usize; 3],
    periodic: &[bool; 2],
) -> [usize; 3] {
    let mut c = [0usize; 3];
    for a in 0..3 {
        let f = ((x[a] - origin[a]) / edge[a]).floor();
        c[a] = if a < 2 && periodic[a] {
            ((f as i64).rem_euclid(dims[a] as i64) as usize).min(dims[a] - 1)
        } else {
            (f.max(0.0) as usize).min(dims[a] - 1)
        };
    }
    c
}

/// Brute-force reference for [`CellGrid::candidate_pairs`] (O(n²); for tests).
pub fn brute_force_pairs(
    pos: &[V3],
    radius: &[f64],
    clump: &[u32],
    skin_m: f64,
) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            if clump[i] == clump[j] {
                continue;
            }
            let cut = radius[i] + radius[j] + skin_m;
            if (pos[j] - pos[i]).norm_squared() < cut * cut {
                out.push((i as u32, j as u32));
            }
        }
    }
    out
}

/// Brute-force reference for [`CellGrid::candidate_pairs`] with a periodic cell (O(9 n²); for
/// tests): a pair is a candidate if the nearest of the 3 × 3 lateral images of sphere j is
/// within reach (independent of the minimum-image formula).
pub fn brute_force_pairs_periodic(
    pos: &[V3],
    radius: &[f64],
    clump: &[u32],
    skin_m: f64,
    cell: &PeriodicCell,
) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            if clump[i] == clump[j] {
                continue;
            }
            // Bring j near i by whole periods, then try the neighbouring images.
            let mut d = pos[j] - pos[i];
            for a in 0..2 {
                d[a] -= cell.length_m[a] * (d[a] / cell.length_m[a]).round();
            }
            let mut best = f64::INFINITY;
            for kx in -1..=1 {
                for ky in -1..=1 {
                    let e = d + V3::new(
                        kx as f64 * cell.length_m[0],
                        ky as f64 * cell.length_m[1],
                        0.0,
                    );
                    best = best.min(e.norm_squared());
                }
            }
            let cut = radius[i] + radius[j] + skin_m;
            if best < cut * cut {
                out.push((i as u32, j as u32));
            }
        }
    }
    out
}

/// Boundary candidates (sphere, body code) sorted: spheres within r + skin of a wall or the probe
/// (with a periodic cell, the sphere's image nearest the probe axis).
pub fn boundary_candidates(
    pos: &[V3],
    radius: &[f64],
    walls: &[Wall],
    probe: Option<&Probe>,
    periodic: Option<&PeriodicCell>,
    skin_m: f64,
    out: &mut Vec<(u32, u32)>,
) {
    let n = pos.len();
    let img = Imager::from(periodic);
    let chunks: Vec<Vec<(u32, u32)>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|ch| {
            let mut v = Vec::new();
            for s in ch * CHUNK..((ch + 1) * CHUNK).min(n) {
                let cut = radius[s] + skin_m;
                for (k, w) in walls.iter().enumerate() {
                    if w.signed_distance(&pos[s]) < cut {
                        v.push((s as u32, k as u32));
                    }
                }
                if let Some(p) = probe {
                    let x = img.near(&pos[s], &p.tip_position_m);
                    if p.surface_point(&x).signed_distance_m < cut {
                        v.push((s as u32, u32::MAX));
                    }
                }
            }
            v
        })
        .collect();
    out.clear();
    for c in chunks {
        out.extend_from_slice(&c);
    }
}

/// Merge, in place: afterwards `list` holds every candidate plus every old entry that is still
/// active (touching or bonded, whatever its distance), with the old history where the key
/// existed, sorted by key. `candidates` are sorted and unique.
///
/// Two passes over the one list, so a rebuild never holds a second copy of it (at 500 k spheres
/// the contact list is the largest part of the state): a forward pass drops the inactive old
/// entries that are no longer candidates (writes never pass reads), then a backward pass opens
/// the gaps for the new candidates (the list only grows, so writes from the end never pass
/// reads either).
pub fn merge_contacts(list: &mut ContactList, candidates: &[(u32, u32)]) {
    let n_old = list.len();
    // A list that predates bond moments has none stored: zero, as `ContactList::moment` reads.
    list.moment_n_m.resize(n_old, [0.0; 3]);
    let move_entry = |l: &mut ContactList, from: usize, to: usize| {
        l.body1[to] = l.body1[from];
        l.body2[to] = l.body2[from];
        l.state[to] = l.state[from];
        l.output[to] = l.output[from];
        l.moment_n_m[to] = l.moment_n_m[from];
    };
    // Forward: keep the candidates and the active entries; count the candidates that are new.
    let (mut kept, mut b, mut new) = (0usize, 0usize, 0usize);
    for a in 0..n_old {
        let key = (list.body1[a], list.body2[a]);
        while b < candidates.len() && candidates[b] < key {
            new += 1;
            b += 1;
        }
        let candidate = candidates.get(b) == Some(&key);
        b += candidate as usize;
        if candidate || list.state[a].flags & FLAG_ACTIVE != 0 {
            if kept != a {
                move_entry(list, a, kept);
            }
            kept += 1;
        }
    }
    new += candidates.len() - b;
    // Backward: spread the kept entries to their final places, new candidates in between.
    let total = kept + new;
    list.body1.truncate(kept);
    list.body2.truncate(kept);
    list.state.truncate(kept);
    list.output.truncate(kept);
    list.moment_n_m.truncate(kept);
    // Exact growth (capacity ≥ len + new; large blocks are remapped, not copied, when they grow).
    list.body1.reserve_exact(new);
    list.body2.reserve_exact(new);
    list.state.reserve_exact(new);
    list.output.reserve_exact(new);
    list.moment_n_m.reserve_exact(new);
    list.body1.resize(total, 0);
    list.body2.resize(total, 0);
    list.state.resize(total, ContactState::default());
    list.output.resize(total, ContactOutput::default());
    list.moment_n_m.resize(total, [0.0; 3]);
    let (mut r, mut c, mut w) = (kept, candidates.len(), total);
    while c > 0 && w > r {
        let ck = candidates[c - 1];
        let rk = (r > 0).then(|| (list.body1[r - 1], list.body2[r - 1]));
        w -= 1;
        match rk {
            Some(k) if k >= ck => {
                move_entry(list, r - 1, w);
                r -= 1;
                c -= (k == ck) as usize;
            }
            _ => {
                list.body1[w] = ck.0;
                list.body2[w] = ck.1;
                list.state[w] = ContactState::default();
                list.output[w] = ContactOutput::default();
                list.moment_n_m[w] = [0.0; 3];
                c -= 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::FLAG_BONDED;
    use rand::{Rng, SeedableRng};
    use std::collections::BTreeMap;

    /// An entry with recognisable history: every field derived from `tag`.
    fn entry(tag: u32, active: bool) -> (ContactState, ContactOutput, [f64; 3]) {
        let t = tag as f64;
        let s = ContactState {
            flags: if active { FLAG_ACTIVE | FLAG_BONDED } else { 0 },
            reference_overlap_m: t * 1e-9,
            normal: [t, t + 0.5, t + 0.25],
            shear_force_n: [-t, 2.0 * t, 0.125],
            normal_strength_n: t + 3.0,
            shear_strength_n: t + 4.0,
        };
        let o = ContactOutput {
            force_n: [t, -t, 1.0],
            overlap_m: t * 2e-9,
            normal_cross_force_n: [0.5, t, -t],
        };
        (s, o, [t * 1e-6, 0.0, -t])
    }

    /// The merge's specification, written the plain way: the union of the candidate keys and
    /// the active old keys, each with the old history if it had one.
    fn reference(old: &ContactList, candidates: &[(u32, u32)]) -> ContactList {
        let mut by_key: BTreeMap<(u32, u32), (ContactState, ContactOutput, [f64; 3])> =
            BTreeMap::new();
        for &k in candidates {
            by_key.insert(k, Default::default());
        }
        for a in 0..old.len() {
            let k = (old.body1[a], old.body2[a]);
            if by_key.contains_key(&k) || old.state[a].flags & FLAG_ACTIVE != 0 {
                by_key.insert(k, (old.state[a], old.output[a], old.moment(a)));
            }
        }
        let mut out = ContactList::default();
        for (k, (s, o, m)) in by_key {
            out.push(k.0, k.1, s, o, m);
        }
        out
    }

    /// The in-place merge gives the reference's list, field for field, on random lists: empty
    /// ones, all-new and all-dropped candidates, lists without stored moments.
    #[test]
    fn in_place_merge_equals_the_plain_union() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for case in 0..400 {
            let keys = 1 + rng.gen_range(0..60u32);
            let key = |i: u32| (i / 8, 8 + i % 8);
            let mut old = ContactList::default();
            for i in 0..keys {
                if rng.gen_bool(0.5) {
                    let (s, o, m) = entry(i + 1, rng.gen_bool(0.4));
                    old.push(key(i).0, key(i).1, s, o, m);
                }
            }
            if case % 7 == 0 {
                old.moment_n_m.clear();
            }
            let p = [0.0, 0.3, 0.7, 1.0][case % 4];
            let candidates: Vec<(u32, u32)> =
                (0..keys).filter(|_| rng.gen_bool(p)).map(key).collect();
            let want = reference(&old, &candidates);
            let mut got = old.clone();
            merge_contacts(&mut got, &candidates);
            assert_eq!(got, want, "case {case}");
        }
    }
}
