//! The primal–dual + threshold solver reaches the global minimum of the binary energy:
//! checked against brute force over all labellings and against an independent max-flow.

use ndarray::Array3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snowpen_core::voxel::CROFTON_26;
use snowpen_core::NoProgress;
use snowpen_segment::{binary_energy, minimise_binary_tv, TvOptions};

/// Converge tightly: no early stop, many iterations (tiny volumes only).
fn tight() -> TvOptions {
    TvOptions {
        max_iterations: 20_000,
        gap_tolerance: 1e-9,
        ..TvOptions::default()
    }
}

fn random_cost(rng: &mut ChaCha8Rng, dims: (usize, usize, usize), scale: f32) -> Array3<f32> {
    Array3::from_shape_fn(dims, |_| rng.gen_range(-scale..scale))
}

fn brute_force_min(cost: &Array3<f32>, beta: f64) -> f64 {
    let n = cost.len();
    let dims = cost.dim();
    let mut best = f64::INFINITY;
    for bits in 0u32..(1 << n) {
        let mask = Array3::from_shape_fn(dims, |(k, j, i)| {
            let idx = (k * dims.1 + j) * dims.2 + i;
            bits >> idx & 1 == 1
        });
        best = best.min(binary_energy(cost.view(), beta, mask.view()));
    }
    best
}

#[test]
fn equals_brute_force_on_all_4096_labellings_of_2x2x3() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for case in 0..12 {
        let cost = random_cost(&mut rng, (2, 2, 3), 1.0);
        // β from "no smoothing" to "everything one label".
        let beta = [0.3, 1.0, 3.0, 8.0][case % 4];
        let (mask, _) = minimise_binary_tv(cost.view(), beta as f32, &tight(), &NoProgress);
        let e = binary_energy(cost.view(), beta, mask.view());
        let e_min = brute_force_min(&cost, beta);
        assert!(
            e - e_min <= 1e-5 * (1.0 + e_min.abs()),
            "case {case}: solver energy {e} > brute-force minimum {e_min}"
        );
    }
}

#[test]
fn equals_brute_force_on_a_3x2x3_volume() {
    // 18 voxels = 262144 labellings; every voxel has edge, face and corner neighbours.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for beta in [0.5, 2.0] {
        let cost = random_cost(&mut rng, (3, 2, 3), 1.0);
        let (mask, _) = minimise_binary_tv(cost.view(), beta as f32, &tight(), &NoProgress);
        let e = binary_energy(cost.view(), beta, mask.view());
        let e_min = brute_force_min(&cost, beta);
        assert!(
            e - e_min <= 1e-5 * (1.0 + e_min.abs()),
            "β={beta}: {e} vs {e_min}"
        );
    }
}

/// Dinic max-flow on a small directed graph with f64 capacities (independent reference).
struct Dinic {
    head: Vec<Vec<usize>>,
    to: Vec<usize>,
    cap: Vec<f64>,
}

impl Dinic {
    fn new(n: usize) -> Self {
        Self {
            head: vec![Vec::new(); n],
            to: Vec::new(),
            cap: Vec::new(),
        }
    }
    fn add(&mut self, a: usize, b: usize, c_ab: f64, c_ba: f64) {
        self.head[a].push(self.to.len());
        self.to.push(b);
        self.cap.push(c_ab);
        self.head[b].push(self.to.len());
        self.to.push(a);
        self.cap.push(c_ba);
    }
    fn max_flow(&mut self, s: usize, t: usize) -> f64 {
        const EPS: f64 = 1e-12;
        let n = self.head.len();
        let mut flow = 0.0;
        loop {
            let mut level = vec![usize::MAX; n];
            level[s] = 0;
            let mut queue = std::collections::VecDeque::from([s]);
            while let Some(u) = queue.pop_front() {
                for &e in &self.head[u] {
                    if self.cap[e] > EPS && level[self.to[e]] == usize::MAX {
                        level[self.to[e]] = level[u] + 1;
                        queue.push_back(self.to[e]);
                    }
                }
            }
            if level[t] == usize::MAX {
                return flow;
            }
            let mut it = vec![0usize; n];
            loop {
                let f = self.dfs(s, t, f64::INFINITY, &level, &mut it);
                if f <= EPS {
                    break;
                }
                flow += f;
            }
        }
    }
    fn dfs(&mut self, u: usize, t: usize, f: f64, level: &[usize], it: &mut [usize]) -> f64 {
        if u == t {
            return f;
        }
        while it[u] < self.head[u].len() {
            let e = self.head[u][it[u]];
            let v = self.to[e];
            if self.cap[e] > 1e-12 && level[v] == level[u] + 1 {
                let d = self.dfs(v, t, f.min(self.cap[e]), level, it);
                if d > 1e-12 {
                    self.cap[e] -= d;
                    self.cap[e ^ 1] += d;
                    return d;
                }
            }
            it[u] += 1;
        }
        0.0
    }
}

/// Minimum of Σ c x + β Σ w |x_p − x_q| by an s–t min cut (x = 1 ⇔ source side).
fn min_cut_energy(cost: &Array3<f32>, beta: f64) -> f64 {
    let (nz, ny, nx) = cost.dim();
    let idx = |k: usize, j: usize, i: usize| (k * ny + j) * nx + i;
    let n = cost.len();
    let (s, t) = (n, n + 1);
    let mut g = Dinic::new(n + 2);
    let mut constant = 0.0;
    for ((k, j, i), &c) in cost.indexed_iter() {
        let c = c as f64;
        let p = idx(k, j, i);
        if c > 0.0 {
            g.add(p, t, c, 0.0); // paid when p is on the source side (x = 1)
        } else {
            g.add(s, p, -c, 0.0); // paid when p is on the sink side (x = 0)
            constant += c;
        }
        for (o, w) in CROFTON_26.iter() {
            let (kk, jj, ii) = (k as isize + o[0], j as isize + o[1], i as isize + o[2]);
            if kk < 0
                || jj < 0
                || ii < 0
                || kk >= nz as isize
                || jj >= ny as isize
                || ii >= nx as isize
            {
                continue;
            }
            let q = idx(kk as usize, jj as usize, ii as usize);
            g.add(p, q, beta * w, beta * w);
        }
    }
    g.max_flow(s, t) + constant
}

#[test]
fn equals_independent_max_flow_on_random_6x6x6() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for beta in [0.2, 1.0, 2.5] {
        let cost = random_cost(&mut rng, (6, 6, 6), 1.0);
        let (mask, _) = minimise_binary_tv(cost.view(), beta as f32, &tight(), &NoProgress);
        let e = binary_energy(cost.view(), beta, mask.view());
        let e_cut = min_cut_energy(&cost, beta);
        assert!(
            (e - e_cut).abs() <= 1e-5 * (1.0 + e_cut.abs()),
            "β={beta}: primal–dual {e} vs max-flow {e_cut}"
        );
    }
}

#[test]
fn equals_max_flow_on_a_noisy_ball_with_default_stopping_rule() {
    // Structured data like a real segmentation (a noisy ball), solved with the production
    // stopping rule (not the tight one): still the global minimum.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 10;
    let cost = Array3::from_shape_fn((n, n, n), |(k, j, i)| {
        let r2 = [k, j, i]
            .iter()
            .map(|&a| (a as f32 - 4.5).powi(2))
            .sum::<f32>();
        let truth = if r2 < 9.0 { -2.0 } else { 2.0 };
        truth + rng.gen_range(-3.0..3.0)
    });
    let beta = 2.0;
    let (mask, stats) =
        minimise_binary_tv(cost.view(), beta as f32, &TvOptions::default(), &NoProgress);
    let e = binary_energy(cost.view(), beta, mask.view());
    let e_cut = min_cut_energy(&cost, beta);
    // The solver's certificate: E(x) − min E ≤ gap · β · voxels, and gap ≤ the tolerance.
    let certified = stats.max_gap_per_voxel * beta * cost.len() as f64;
    assert!(stats.max_gap_per_voxel <= TvOptions::default().gap_tolerance);
    assert!(
        e >= e_cut - 1e-6 * (1.0 + e_cut.abs()),
        "below the max-flow minimum: {e} < {e_cut}"
    );
    assert!(
        e - e_cut <= certified + 1e-6 * (1.0 + e_cut.abs()),
        "excess {} above the certified bound {certified} ({} iterations)",
        e - e_cut,
        stats.max_iterations_used
    );
    // With a tight tolerance the same data reaches the max-flow energy.
    let tight_opts = TvOptions {
        gap_tolerance: 1e-8,
        max_iterations: 20_000,
        ..TvOptions::default()
    };
    let (mask, _) = minimise_binary_tv(cost.view(), beta as f32, &tight_opts, &NoProgress);
    let e = binary_energy(cost.view(), beta, mask.view());
    assert!(
        (e - e_cut).abs() <= 1e-5 * (1.0 + e_cut.abs()),
        "tight: {e} vs {e_cut}"
    );
}

#[test]
fn blocks_with_halo_match_the_single_block_solution() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = 40;
    let cost = Array3::from_shape_fn((n, n, n), |(k, j, i)| {
        let s = ((k as f32 * 0.4).sin() + (j as f32 * 0.3).cos() + (i as f32 * 0.35).sin()) * 2.0;
        s + rng.gen_range(-2.0..2.0)
    });
    let beta = 1.5;
    let whole = TvOptions {
        block_core_vox: 64,
        ..TvOptions::default()
    };
    let blocked = TvOptions {
        block_core_vox: 16,
        block_halo_vox: 10,
        ..TvOptions::default()
    };
    let (a, sa) = minimise_binary_tv(cost.view(), beta, &whole, &NoProgress);
    let (b, sb) = minimise_binary_tv(cost.view(), beta, &blocked, &NoProgress);
    assert_eq!(sa.blocks, 1);
    assert_eq!(sb.blocks, 27);
    let differ = a.iter().zip(b.iter()).filter(|(x, y)| x != y).count();
    assert!(
        differ as f64 <= 1e-3 * a.len() as f64,
        "{differ} voxels differ between block layouts"
    );
}

#[test]
fn beta_zero_is_voxelwise_and_huge_beta_gives_one_label() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let cost = random_cost(&mut rng, (5, 6, 7), 1.0);
    let (m0, _) = minimise_binary_tv(cost.view(), 0.0, &TvOptions::default(), &NoProgress);
    assert!(m0.iter().zip(cost.iter()).all(|(&m, &c)| m == (c < 0.0)));
    let total: f32 = cost.iter().sum();
    let (m1, _) = minimise_binary_tv(cost.view(), 1e3, &tight(), &NoProgress);
    // With an enormous area price the minimiser is constant: all ice iff Σc < 0.
    assert!(m1.iter().all(|&m| m == (total < 0.0)));
}
