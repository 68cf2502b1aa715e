//! Broad phase: a uniform cell grid (counting sort of spheres by cell) producing Verlet
//! candidate lists, and the merge of new candidates with the persistent contact list.

use rayon::prelude::*;

use crate::geometry::{Probe, Wall};
use crate::state::{ContactList, ContactOutput, ContactState, FLAG_ACTIVE, V3};

/// Spheres per parallel work item in the candidate search.
const CHUNK: usize = 1024;

/// Reusable cell grid.
#[derive(Debug, Default, Clone)]
pub struct CellGrid {
    origin: V3,
    cell_m: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
    cell_of: Vec<u32>,
}

impl CellGrid {
    fn cell_coords(&self, x: &V3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let f = ((x[a] - self.origin[a]) / self.cell_m).floor();
            c[a] = (f.max(0.0) as usize).min(self.dims[a] - 1);
        }
        c
    }

    /// Bin the spheres into cells of edge ≥ `min_cell_m`.
    pub fn build(&mut self, pos: &[V3], min_cell_m: f64) {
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
        let mut cell = min_cell_m.max(1e-300);
        let ext = hi - lo;
        // Cap the number of cells at ~2 per sphere (sparse or exploded scenes).
        loop {
            let d: Vec<usize> = (0..3)
                .map(|a| ((ext[a] / cell).floor() as usize + 1).max(1))
                .collect();
            let total = d[0] as f64 * d[1] as f64 * d[2] as f64;
            if total <= (2 * n + 64) as f64 {
                self.dims = [d[0], d[1], d[2]];
                break;
            }
            cell *= 1.25;
        }
        self.origin = lo;
        self.cell_m = cell;
        let ncell = self.dims[0] * self.dims[1] * self.dims[2];
        self.cell_of.resize(n, 0);
        let dims = self.dims;
        let (origin, cm) = (self.origin, self.cell_m);
        self.cell_of.par_iter_mut().zip(pos).for_each(|(c, x)| {
            let mut k = [0usize; 3];
            for a in 0..3 {
                let f = ((x[a] - origin[a]) / cm).floor();
                k[a] = (f.max(0.0) as usize).min(dims[a] - 1);
            }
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

    /// Candidate pairs (i < j, different clumps, |x_i − x_j| < r_i + r_j + skin), sorted.
    pub fn candidate_pairs(
        &self,
        pos: &[V3],
        radius: &[f64],
        clump: &[u32],
        skin_m: f64,
        out: &mut Vec<(u32, u32)>,
    ) {
        let n = pos.len();
        let chunks: Vec<Vec<(u32, u32)>> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|ch| {
                let mut v = Vec::new();
                let mut row: Vec<u32> = Vec::new();
                for i in ch * CHUNK..((ch + 1) * CHUNK).min(n) {
                    row.clear();
                    let xi = pos[i];
                    let c = self.cell_coords(&xi);
                    for dz in -1i64..=1 {
                        let z = c[2] as i64 + dz;
                        if z < 0 || z >= self.dims[2] as i64 {
                            continue;
                        }
                        for dy in -1i64..=1 {
                            let y = c[1] as i64 + dy;
                            if y < 0 || y >= self.dims[1] as i64 {
                                continue;
                            }
                            for dx in -1i64..=1 {
                                let x = c[0] as i64 + dx;
                                if x < 0 || x >= self.dims[0] as i64 {
                                    continue;
                                }
                                let cell = ((z as usize * self.dims[1] + y as usize)
                                    * self.dims[0])
                                    + x as usize;
                                let (a, b) = (self.cell_start[cell], self.cell_start[cell + 1]);
                                for &j in &self.sorted[a as usize..b as usize] {
                                    let j = j as usize;
                                    if j <= i || clump[j] == clump[i] {
                                        continue;
                                    }
                                    let cut = radius[i] + radius[j] + skin_m;
                                    if (pos[j] - xi).norm_squared() < cut * cut {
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

/// Boundary candidates (sphere, body code) sorted: spheres within r + skin of a wall or the probe.
pub fn boundary_candidates(
    pos: &[V3],
    radius: &[f64],
    walls: &[Wall],
    probe: Option<&Probe>,
    skin_m: f64,
    out: &mut Vec<(u32, u32)>,
) {
    let n = pos.len();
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
                    if p.surface_point(&pos[s]).signed_distance_m < cut {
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

/// Merge: the new list holds every candidate plus every old entry that is still active
/// (touching or bonded, whatever its distance), with the old history where the key existed.
pub fn merge_contacts(old: &ContactList, candidates: &[(u32, u32)], out: &mut ContactList) {
    out.clear();
    let (mut a, mut b) = (0usize, 0usize);
    while a < old.len() || b < candidates.len() {
        let ka = (a < old.len()).then(|| (old.body1[a], old.body2[a]));
        let kb = candidates.get(b).copied();
        match (ka, kb) {
            (Some(x), Some(y)) if x == y => {
                out.push(x.0, x.1, old.state[a], old.output[a], old.moment(a));
                a += 1;
                b += 1;
            }
            (Some(x), Some(y)) if x < y => {
                if old.state[a].flags & FLAG_ACTIVE != 0 {
                    out.push(x.0, x.1, old.state[a], old.output[a], old.moment(a));
                }
                a += 1;
            }
            (Some(x), None) => {
                if old.state[a].flags & FLAG_ACTIVE != 0 {
                    out.push(x.0, x.1, old.state[a], old.output[a], old.moment(a));
                }
                a += 1;
            }
            (_, Some(y)) => {
                out.push(
                    y.0,
                    y.1,
                    ContactState::default(),
                    ContactOutput::default(),
                    [0.0; 3],
                );
                b += 1;
            }
            (None, None) => unreachable!(),
        }
    }
}
