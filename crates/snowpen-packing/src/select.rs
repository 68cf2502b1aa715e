//! Thinning of a grain's medial balls: R_min filter, deletion rate D, connectivity repair.
//!
//! Input balls are sorted by decreasing radius (ties: raster order), index 0 is the largest.

use crate::index::PointIndex;
use crate::medial::Ball;
use crate::medial::GrainPatch;
use crate::params::{ConnectMode, DeletionRule};
use std::cmp::Ordering;
use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

/// Heap entry of the nested thinning: larger ρ first, then larger radius, then smaller index.
#[derive(Debug, Clone, Copy)]
struct Entry {
    rho: f64,
    radius: f64,
    index: usize,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        self.rho
            .total_cmp(&other.rho)
            .then(self.radius.total_cmp(&other.radius))
            .then(other.index.cmp(&self.index))
    }
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Nested farthest-first thinning. Returns the balls kept at rate `d`, as ascending indices.
///
/// ρ(j, S) = min over selected i with r_i ≥ r_j of |c_j − c_i| / r_i ("distance in units of the
/// larger, kept ball"). Starting from S = {ball 0}, repeatedly select the ball of largest ρ
/// (ties: larger radius, then lower index); its insertion level λ is that ρ. λ is non-increasing
/// along the order, and the order does not depend on `d`, so the balls with λ > d form a nested
/// family: kept(d₂) ⊆ kept(d₁) for d₂ ≥ d₁. Every deleted ball j has its centre within d·r_i of a
/// kept ball i with r_i ≥ r_j.
pub fn nested_keep(balls: &[Ball], index: &PointIndex<3>, d: f64) -> Vec<usize> {
    let n = balls.len();
    if n == 0 {
        return Vec::new();
    }
    if d <= 0.0 {
        return (0..n).collect();
    }
    let mut rho = vec![f64::INFINITY; n];
    let mut selected = vec![false; n];
    let mut heap = BinaryHeap::with_capacity(n);
    let c0 = balls[0].center;
    let r0 = balls[0].radius;
    selected[0] = true;
    for j in 1..n {
        rho[j] = dist(&balls[j].center, &c0) / r0;
        heap.push(Entry {
            rho: rho[j],
            radius: balls[j].radius,
            index: j,
        });
    }
    while let Some(e) = heap.pop() {
        let j = e.index;
        if selected[j] || e.rho.to_bits() != rho[j].to_bits() {
            continue; // stale entry
        }
        if e.rho <= d {
            break; // every remaining ball has ρ ≤ d: deleted
        }
        selected[j] = true;
        let cj = balls[j].center;
        let rj = balls[j].radius;
        // Only balls with ρ_k > |c_k − c_j| / r_j change; all ρ_k ≤ λ = e.rho.
        for k in index.within(&cj, e.rho * rj) {
            let k = k as usize;
            if selected[k] || balls[k].radius > rj {
                continue;
            }
            let new = dist(&balls[k].center, &cj) / rj;
            if new < rho[k] {
                rho[k] = new;
                heap.push(Entry {
                    rho: new,
                    radius: balls[k].radius,
                    index: k,
                });
            }
        }
    }
    (0..n).filter(|&i| selected[i]).collect()
}

/// The literal sweep of science.md §3.2 at rate `d`: by decreasing radius, keep ball i and delete
/// every not-yet-kept j with |c_j − c_i| < d·r_i. Returns ascending kept indices.
pub fn sweep_keep(balls: &[Ball], index: &PointIndex<3>, d: f64) -> Vec<usize> {
    let n = balls.len();
    let mut deleted = vec![false; n];
    let mut kept = Vec::new();
    for i in 0..n {
        if deleted[i] {
            continue;
        }
        kept.push(i);
        if d <= 0.0 {
            continue;
        }
        let ri = balls[i].radius;
        for j in index.within(&balls[i].center, d * ri) {
            let j = j as usize;
            if j > i && dist(&balls[j].center, &balls[i].center) < d * ri {
                deleted[j] = true;
            }
        }
    }
    kept
}

/// Result of [`thin`].
#[derive(Debug, Clone, PartialEq)]
pub struct Thinned {
    /// Kept ball indices, ascending (i.e. by decreasing radius).
    pub kept: Vec<usize>,
    /// Balls added by the connectivity repair (subset of `kept`).
    pub bridging: usize,
    /// Bridging balls below R_min.
    pub bridging_below_r_min: usize,
    /// True if the union of the kept balls is connected (overlap graph).
    pub connected: bool,
}

/// Lazy greedy order of `candidates` (indices into `balls`, ascending) by marginal coverage of
/// the grain voxels of `patch`: each step takes the ball covering the most not-yet-covered voxel
/// centres (ties: lower index = larger radius). Balls that add nothing come last, in index order.
pub fn coverage_order(balls: &[Ball], candidates: &[usize], patch: &GrainPatch) -> Vec<usize> {
    let (nz, ny, nx) = patch.mask.dim();
    let corner = patch.corner;
    let lists: Vec<Vec<u32>> = candidates
        .iter()
        .map(|&c| {
            let b = &balls[c];
            // Patch index of coordinate x (voxel units): x − corner − ½.
            let pc = [
                b.center[2] - corner[0] as f64 - 0.5,
                b.center[1] - corner[1] as f64 - 0.5,
                b.center[0] - corner[2] as f64 - 0.5,
            ];
            let r = b.radius;
            let r2 = r * r * (1.0 - 1e-9);
            let rng = |a: usize, n: usize| {
                let lo = (pc[a] - r).floor().max(0.0) as usize;
                let hi = ((pc[a] + r).ceil() as usize).min(n - 1);
                lo..=hi
            };
            let mut v = Vec::new();
            for k in rng(0, nz) {
                for j in rng(1, ny) {
                    for i in rng(2, nx) {
                        let d2 = (k as f64 - pc[0]).powi(2)
                            + (j as f64 - pc[1]).powi(2)
                            + (i as f64 - pc[2]).powi(2);
                        if d2 < r2 && patch.mask[[k, j, i]] {
                            v.push(((k * ny + j) * nx + i) as u32);
                        }
                    }
                }
            }
            v
        })
        .collect();
    let mut covered = vec![false; nz * ny * nx];
    let mut heap: BinaryHeap<(usize, Reverse<usize>)> = lists
        .iter()
        .enumerate()
        .map(|(t, l)| (l.len(), Reverse(t)))
        .collect();
    let mut order = Vec::with_capacity(candidates.len());
    while let Some((bound, Reverse(t))) = heap.pop() {
        let gain = lists[t].iter().filter(|&&v| !covered[v as usize]).count();
        if gain == bound {
            order.push(candidates[t]);
            for &v in &lists[t] {
                covered[v as usize] = true;
            }
        } else {
            heap.push((gain, Reverse(t)));
        }
    }
    order
}

/// Applies the rule at rate `d` and the R_min filter (`r_min` voxels; ball 0 always kept), then
/// enforces connectivity per `connect`. `patch` (the grain) is needed by [`DeletionRule::Coverage`].
pub fn thin(
    balls: &[Ball],
    rule: DeletionRule,
    d: f64,
    r_min: f64,
    connect: ConnectMode,
    patch: &GrainPatch,
) -> Thinned {
    if balls.is_empty() {
        return Thinned {
            kept: Vec::new(),
            bridging: 0,
            bridging_below_r_min: 0,
            connected: true,
        };
    }
    let centers: Vec<[f64; 3]> = balls.iter().map(|b| b.center).collect();
    let index = PointIndex::new(&centers);
    let by_rule = match rule {
        DeletionRule::Nested => nested_keep(balls, &index, d),
        DeletionRule::RadiusSweep => sweep_keep(balls, &index, d),
        DeletionRule::Coverage => {
            let eligible: Vec<usize> = (0..balls.len())
                .filter(|&i| i == 0 || balls[i].radius >= r_min)
                .collect();
            let order = coverage_order(balls, &eligible, patch);
            let m = (((1.0 - d) * eligible.len() as f64).ceil() as usize).clamp(1, eligible.len());
            let mut k = order[..m].to_vec();
            k.sort_unstable();
            k
        }
    };
    let mut keep = vec![false; balls.len()];
    for i in by_rule {
        if i == 0 || balls[i].radius >= r_min {
            keep[i] = true;
        }
    }
    keep[0] = true;
    let r = match connect {
        ConnectMode::Bridge => reconnect(balls, &mut keep, &index, r_min),
        ConnectMode::DropDetached | ConnectMode::Off => Thinned {
            kept: Vec::new(),
            bridging: 0,
            bridging_below_r_min: 0,
            connected: check_or_drop(
                balls,
                &mut keep,
                &index,
                connect == ConnectMode::DropDetached,
            ),
        },
    };
    Thinned {
        kept: (0..balls.len()).filter(|&i| keep[i]).collect(),
        ..r
    }
}

/// Overlap graph of all balls: `adj[i]` = balls j ≠ i with |c_i − c_j| < r_i + r_j, ascending.
fn overlap_adjacency(balls: &[Ball], index: &PointIndex<3>) -> Vec<Vec<u32>> {
    let r_max = balls.iter().map(|b| b.radius).fold(0.0, f64::max);
    balls
        .iter()
        .enumerate()
        .map(|(i, b)| {
            index
                .within(&b.center, b.radius + r_max)
                .into_iter()
                .filter(|&j| j as usize != i && overlap(b, &balls[j as usize]))
                .collect()
        })
        .collect()
}

/// Marks the kept balls connected to ball 0 through kept balls.
fn main_component(adj: &[Vec<u32>], keep: &[bool]) -> Vec<bool> {
    let mut in_main = vec![false; keep.len()];
    in_main[0] = true;
    let mut stack = vec![0usize];
    while let Some(i) = stack.pop() {
        for &j in &adj[i] {
            let j = j as usize;
            if keep[j] && !in_main[j] {
                in_main[j] = true;
                stack.push(j);
            }
        }
    }
    in_main
}

/// Re-inserts balls until the union of the balls marked in `keep` is connected. One
/// breadth-first search grows the component of ball 0 through non-kept balls (first only balls
/// ≥ `r_min`, then any); whenever it reaches a kept ball of another component, the chain of
/// non-kept balls that led there is re-inserted and that component joins the search. Returns the
/// counts (`kept` left empty); `index` indexes all ball centres.
pub fn reconnect(balls: &[Ball], keep: &mut [bool], index: &PointIndex<3>, r_min: f64) -> Thinned {
    let n = balls.len();
    let adj = overlap_adjacency(balls, index);
    let mut bridging = 0;
    let mut bridging_below = 0;
    let mut connected = false;
    for tier in 0..2 {
        let mut seen = main_component(&adj, keep);
        if (0..n).all(|i| !keep[i] || seen[i]) {
            connected = true;
            break;
        }
        let mut parent = vec![usize::MAX; n];
        let mut queue: VecDeque<usize> = (0..n).filter(|&i| seen[i]).collect();
        while let Some(i) = queue.pop_front() {
            for &j in &adj[i] {
                let j = j as usize;
                if seen[j] {
                    continue;
                }
                if keep[j] {
                    // Another component: re-insert the chain from i back to a kept ball …
                    let mut p = i;
                    while !keep[p] {
                        keep[p] = true;
                        bridging += 1;
                        if balls[p].radius < r_min {
                            bridging_below += 1;
                        }
                        p = parent[p];
                    }
                    // … and let that whole component join the search.
                    seen[j] = true;
                    let mut stack = vec![j];
                    while let Some(x) = stack.pop() {
                        queue.push_back(x);
                        for &y in &adj[x] {
                            let y = y as usize;
                            if keep[y] && !seen[y] {
                                seen[y] = true;
                                stack.push(y);
                            }
                        }
                    }
                    continue;
                }
                if tier == 0 && balls[j].radius < r_min {
                    continue;
                }
                seen[j] = true;
                parent[j] = i;
                queue.push_back(j);
            }
        }
        if (0..n).all(|i| !keep[i] || seen[i]) {
            connected = true;
            break;
        }
    }
    Thinned {
        kept: Vec::new(),
        bridging,
        bridging_below_r_min: bridging_below,
        connected,
    }
}

fn overlap(a: &Ball, b: &Ball) -> bool {
    dist(&a.center, &b.center) < a.radius + b.radius
}

/// True if the kept balls form one connected union; with `drop`, first removes every kept ball
/// not connected to ball 0.
fn check_or_drop(balls: &[Ball], keep: &mut [bool], index: &PointIndex<3>, drop: bool) -> bool {
    let adj = overlap_adjacency(balls, index);
    let main = main_component(&adj, keep);
    if drop {
        for (k, m) in keep.iter_mut().zip(&main) {
            *k = *k && *m;
        }
    }
    (0..balls.len()).all(|i| !keep[i] || main[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball(x: f64, y: f64, z: f64, r: f64) -> Ball {
        Ball {
            center: [x, y, z],
            radius: r,
        }
    }

    /// Five balls where the literal sweep keeps more balls at D = 0.7 than at D = 0.5
    /// (A deletes B only at 0.7; B would have deleted C and E).
    fn counterexample() -> Vec<Ball> {
        vec![
            ball(0.0, 0.0, 0.0, 10.0), // A
            ball(6.0, 0.0, 0.0, 9.9),  // B: 6 from A
            ball(6.0, 4.9, 0.0, 9.5),  // C: 4.9 from B, 7.75 from A
            ball(6.0, -4.9, 0.0, 9.4), // E: 4.9 from B, 9.8 from C
        ]
    }

    #[test]
    fn literal_sweep_is_not_monotone_but_nested_rule_is() {
        let b = counterexample();
        let idx = PointIndex::new(&b.iter().map(|b| b.center).collect::<Vec<_>>());
        assert_eq!(sweep_keep(&b, &idx, 0.5), vec![0, 1]);
        assert_eq!(sweep_keep(&b, &idx, 0.7), vec![0, 2, 3]);
        let mut prev: Option<Vec<usize>> = None;
        for step in 0..=20 {
            let d = step as f64 / 20.0;
            let k = nested_keep(&b, &idx, d);
            if let Some(p) = &prev {
                assert!(k.iter().all(|i| p.contains(i)), "not nested at d = {d}");
            }
            prev = Some(k);
        }
    }

    #[test]
    fn nested_rule_is_nested_and_covers_on_random_balls() {
        let mut s = 7u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut balls: Vec<Ball> = (0..400)
            .map(|_| ball(rnd() * 30.0, rnd() * 20.0, rnd() * 10.0, 1.0 + rnd() * 5.0))
            .collect();
        balls.sort_by(|a, b| b.radius.total_cmp(&a.radius));
        let idx = PointIndex::new(&balls.iter().map(|b| b.center).collect::<Vec<_>>());
        let mut prev = nested_keep(&balls, &idx, 0.0);
        assert_eq!(prev.len(), balls.len());
        for d in [0.1, 0.3, 0.5, 0.7, 0.8, 0.9, 1.0] {
            let k = nested_keep(&balls, &idx, d);
            assert!(k.iter().all(|i| prev.binary_search(i).is_ok()), "d = {d}");
            // Coverage: every deleted ball lies within d·r_i of a kept ball i with r_i ≥ r_j.
            for j in 0..balls.len() {
                if k.binary_search(&j).is_ok() {
                    continue;
                }
                assert!(k.iter().any(|&i| balls[i].radius >= balls[j].radius
                    && dist(&balls[i].center, &balls[j].center) <= d * balls[i].radius + 1e-12));
            }
            prev = k;
        }
    }

    #[test]
    fn repair_reconnects_through_small_balls() {
        // A chain of 11 balls of radius 3, 1 apart, but the middle ones are small (1.2).
        let mut balls: Vec<Ball> = (0..11)
            .map(|i| {
                let r = if (4..=6).contains(&i) { 1.2 } else { 3.0 };
                ball(i as f64 * 1.5, 0.0, 0.0, r)
            })
            .collect();
        balls.sort_by(|a, b| b.radius.total_cmp(&a.radius));
        // R_min = 2 removes the small ones; the two ends then do not overlap (gap ≥ 6 - 6).
        let labels = ndarray::Array3::<u32>::from_elem((3, 3, 3), 1);
        let patch = GrainPatch::new(
            labels.view(),
            1,
            crate::medial::BBox {
                lo: [0; 3],
                hi: [2; 3],
            },
        );
        let t = thin(
            &balls,
            DeletionRule::Nested,
            0.0,
            2.0,
            ConnectMode::Bridge,
            &patch,
        );
        assert!(t.connected);
        assert!(t.bridging_below_r_min >= 1);
        let no_bridge: Vec<usize> = (0..balls.len())
            .filter(|&i| balls[i].radius >= 2.0)
            .collect();
        assert!(t.kept.len() > no_bridge.len());
    }
}
