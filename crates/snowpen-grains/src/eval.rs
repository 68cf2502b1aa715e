//! Accuracy of a grain segmentation against ground truth (synthetic samples).
//!
//! - Adjusted Rand index of the voxel labels over the voxels that are ice in either labelling.
//! - Grains are matched by maximum voxel overlap (ties: smaller id), in both directions.
//! - A true bond `(a, b)` is *found* if its grains match two different predicted grains that
//!   share a bond (recall); a predicted bond is *correct* if its grains match two different
//!   true grains that share a true bond (precision).
//! - Relative bond-area error `|A_pred − A_true| / A_true` over the found true bonds.

use std::collections::{HashMap, HashSet};

use ndarray::ArrayView3;

/// A bond reduced to what the evaluation needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BondArea {
    /// One grain.
    pub a: u32,
    /// The other grain.
    pub b: u32,
    /// Area [m²].
    pub area_m2: f64,
}

/// Scores of one predicted segmentation.
#[derive(Debug, Clone, PartialEq)]
pub struct Scores {
    /// Adjusted Rand index (1 = identical partitions).
    pub ari: f64,
    /// True grain count.
    pub true_grains: usize,
    /// Predicted grain count.
    pub predicted_grains: usize,
    /// (predicted − true) / true grain count.
    pub grain_count_error: f64,
    /// True bonds.
    pub true_bonds: usize,
    /// Predicted bonds.
    pub predicted_bonds: usize,
    /// Found true bonds / true bonds (NaN-free: 1 if there is no true bond).
    pub bond_recall: f64,
    /// Correct predicted bonds / predicted bonds (1 if there is no predicted bond).
    pub bond_precision: f64,
    /// Median relative area error over the found true bonds (NaN if none found).
    pub median_area_error: f64,
    /// Median signed relative area error (A_pred − A_true) / A_true (NaN if none found).
    pub median_signed_area_error: f64,
}

fn comb2(n: u64) -> f64 {
    let n = n as f64;
    n * (n - 1.0) / 2.0
}

/// For each label of `from`, the label of `to` it overlaps most (0 if it overlaps only 0).
fn best_match(counts: &HashMap<(u32, u32), u64>, swap: bool) -> HashMap<u32, u32> {
    let mut best: HashMap<u32, (u64, u32)> = HashMap::new();
    for (&(t, p), &n) in counts {
        let (from, to) = if swap { (p, t) } else { (t, p) };
        if from == 0 || to == 0 {
            continue;
        }
        let e = best.entry(from).or_insert((0, u32::MAX));
        if n > e.0 || (n == e.0 && to < e.1) {
            *e = (n, to);
        }
    }
    best.into_iter().map(|(k, (_, v))| (k, v)).collect()
}

/// Scores `predicted` against `truth` (label grids of the same shape, 0 = not ice).
pub fn score(
    truth: ArrayView3<u32>,
    truth_bonds: &[BondArea],
    predicted: ArrayView3<u32>,
    predicted_bonds: &[BondArea],
) -> Scores {
    assert_eq!(
        truth.shape(),
        predicted.shape(),
        "label grids differ in shape"
    );
    let mut counts: HashMap<(u32, u32), u64> = HashMap::new();
    for (&t, &p) in truth.iter().zip(predicted.iter()) {
        if t != 0 || p != 0 {
            *counts.entry((t, p)).or_default() += 1;
        }
    }
    // ARI over voxels that are ice in either labelling.
    let mut rows: HashMap<u32, u64> = HashMap::new();
    let mut cols: HashMap<u32, u64> = HashMap::new();
    let mut total = 0u64;
    let mut sum_ij = 0.0;
    for (&(t, p), &n) in &counts {
        *rows.entry(t).or_default() += n;
        *cols.entry(p).or_default() += n;
        total += n;
        sum_ij += comb2(n);
    }
    let sum_a: f64 = rows.values().map(|&n| comb2(n)).sum();
    let sum_b: f64 = cols.values().map(|&n| comb2(n)).sum();
    let expected = sum_a * sum_b / comb2(total).max(1.0);
    let max_index = 0.5 * (sum_a + sum_b);
    let ari = if (max_index - expected).abs() < 1e-12 {
        1.0
    } else {
        (sum_ij - expected) / (max_index - expected)
    };
    let true_grains = rows.keys().filter(|&&t| t != 0).count();
    let predicted_grains = cols.keys().filter(|&&p| p != 0).count();
    let t2p = best_match(&counts, false);
    let p2t = best_match(&counts, true);
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let pred_set: HashSet<(u32, u32)> = predicted_bonds.iter().map(|b| key(b.a, b.b)).collect();
    let pred_area: HashMap<(u32, u32), f64> = predicted_bonds
        .iter()
        .map(|b| (key(b.a, b.b), b.area_m2))
        .collect();
    let true_set: HashSet<(u32, u32)> = truth_bonds.iter().map(|b| key(b.a, b.b)).collect();
    let mut found = 0usize;
    let mut errors = Vec::new();
    let mut signed = Vec::new();
    for tb in truth_bonds {
        let (Some(&pa), Some(&pb)) = (t2p.get(&tb.a), t2p.get(&tb.b)) else {
            continue;
        };
        if pa == pb || !pred_set.contains(&key(pa, pb)) {
            continue;
        }
        found += 1;
        let a = pred_area[&key(pa, pb)];
        errors.push((a - tb.area_m2).abs() / tb.area_m2);
        signed.push((a - tb.area_m2) / tb.area_m2);
    }
    let correct = predicted_bonds
        .iter()
        .filter(|pb| match (p2t.get(&pb.a), p2t.get(&pb.b)) {
            (Some(&ta), Some(&tb)) => ta != tb && true_set.contains(&key(ta, tb)),
            _ => false,
        })
        .count();
    Scores {
        ari,
        true_grains,
        predicted_grains,
        grain_count_error: (predicted_grains as f64 - true_grains as f64)
            / (true_grains.max(1) as f64),
        true_bonds: truth_bonds.len(),
        predicted_bonds: predicted_bonds.len(),
        bond_recall: if truth_bonds.is_empty() {
            1.0
        } else {
            found as f64 / truth_bonds.len() as f64
        },
        bond_precision: if predicted_bonds.is_empty() {
            1.0
        } else {
            correct as f64 / predicted_bonds.len() as f64
        },
        median_area_error: snowpen_core::median(&errors).unwrap_or(f64::NAN),
        median_signed_area_error: snowpen_core::median(&signed).unwrap_or(f64::NAN),
    }
}

/// The true bonds whose two grains both match the same predicted grain (maximum overlap, as in
/// [`score`]): the contacts a segmentation merged away, with their true areas.
pub fn merged_true_bonds(
    truth: ArrayView3<u32>,
    truth_bonds: &[BondArea],
    predicted: ArrayView3<u32>,
) -> Vec<BondArea> {
    assert_eq!(
        truth.shape(),
        predicted.shape(),
        "label grids differ in shape"
    );
    let mut counts: HashMap<(u32, u32), u64> = HashMap::new();
    for (&t, &p) in truth.iter().zip(predicted.iter()) {
        if t != 0 || p != 0 {
            *counts.entry((t, p)).or_default() += 1;
        }
    }
    let t2p = best_match(&counts, false);
    truth_bonds
        .iter()
        .filter(|tb| match (t2p.get(&tb.a), t2p.get(&tb.b)) {
            (Some(pa), Some(pb)) => pa == pb,
            _ => false,
        })
        .copied()
        .collect()
}

/// Adjusted Rand index over the voxels that are ice in both labellings (label > 0 in `truth`
/// and in `predicted`): how well the split agrees where both see ice, without the voxels that
/// a segmentation gained or lost (which [`score`] counts as one extra class).
pub fn ari_on_common_ice(truth: ArrayView3<u32>, predicted: ArrayView3<u32>) -> f64 {
    assert_eq!(
        truth.shape(),
        predicted.shape(),
        "label grids differ in shape"
    );
    let (t, p): (Vec<u32>, Vec<u32>) = truth
        .iter()
        .zip(predicted.iter())
        .filter(|(&t, &p)| t > 0 && p > 0)
        .map(|(&t, &p)| (t, p))
        .unzip();
    let n = t.len();
    let t = ArrayView3::from_shape((1, 1, n), &t).expect("a 1 × 1 × n view of n labels");
    let p = ArrayView3::from_shape((1, 1, n), &p).expect("a 1 × 1 × n view of n labels");
    score(t, &[], p, &[]).ari
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    #[test]
    fn identical_partitions_score_perfectly_and_relabelling_does_not_matter() {
        let t = Array3::from_shape_vec((1, 1, 6), vec![1, 1, 2, 2, 0, 3]).unwrap();
        let p = Array3::from_shape_vec((1, 1, 6), vec![7, 7, 5, 5, 0, 9]).unwrap();
        let tb = [BondArea {
            a: 1,
            b: 2,
            area_m2: 2.0,
        }];
        let pb = [BondArea {
            a: 7,
            b: 5,
            area_m2: 2.5,
        }];
        let s = score(t.view(), &tb, p.view(), &pb);
        assert!((s.ari - 1.0).abs() < 1e-12);
        assert_eq!(s.grain_count_error, 0.0);
        assert_eq!(s.bond_recall, 1.0);
        assert_eq!(s.bond_precision, 1.0);
        assert!((s.median_area_error - 0.25).abs() < 1e-12);
    }

    #[test]
    fn ari_of_a_known_contingency_table() {
        // Truth {0,0,0,1,1,1}, prediction {0,0,1,1,2,2} (labels shifted by one to avoid 0):
        // the adjusted Rand index of this classic pair is 0.24242424...
        let t = Array3::from_shape_vec((1, 1, 6), vec![1, 1, 1, 2, 2, 2]).unwrap();
        let p = Array3::from_shape_vec((1, 1, 6), vec![1, 1, 2, 2, 3, 3]).unwrap();
        let s = score(t.view(), &[], p.view(), &[]);
        assert!((s.ari - 0.242_424_242_424_242_4).abs() < 1e-12, "{}", s.ari);
        assert!((s.grain_count_error - 0.5).abs() < 1e-12);
    }

    #[test]
    fn merged_grains_lose_their_bond() {
        let t = Array3::from_shape_vec((1, 1, 4), vec![1, 1, 2, 2]).unwrap();
        let p = Array3::from_shape_vec((1, 1, 4), vec![1, 1, 1, 1]).unwrap();
        let tb = [BondArea {
            a: 1,
            b: 2,
            area_m2: 1.0,
        }];
        let s = score(t.view(), &tb, p.view(), &[]);
        assert_eq!(s.bond_recall, 0.0);
        assert!(s.median_area_error.is_nan());
        assert_eq!(s.bond_precision, 1.0);
    }

    /// Adjusted Rand index by its definition over all voxel pairs (O(n²)), for small grids.
    fn brute_force_ari(t: &[u32], p: &[u32]) -> f64 {
        let idx: Vec<usize> = (0..t.len()).filter(|&i| t[i] != 0 || p[i] != 0).collect();
        let (mut both, mut same_t, mut same_p, mut pairs) = (0.0, 0.0, 0.0, 0.0);
        for (k, &i) in idx.iter().enumerate() {
            for &j in &idx[k + 1..] {
                let st = t[i] == t[j];
                let sp = p[i] == p[j];
                both += (st && sp) as u8 as f64;
                same_t += st as u8 as f64;
                same_p += sp as u8 as f64;
                pairs += 1.0;
            }
        }
        let expected = same_t * same_p / pairs;
        (both - expected) / (0.5 * (same_t + same_p) - expected)
    }

    #[test]
    fn ari_equals_the_pair_counting_definition_on_random_small_grids() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for case in 0..40 {
            let n = 3 * 3 * 4;
            let t: Vec<u32> = (0..n).map(|_| rng.gen_range(0..4)).collect();
            let p: Vec<u32> = (0..n)
                .map(|i| {
                    if rng.gen_bool(0.7) {
                        t[i] * 3
                    } else {
                        rng.gen_range(0..5)
                    }
                })
                .collect();
            let ta = Array3::from_shape_vec((3, 3, 4), t.clone()).unwrap();
            let pa = Array3::from_shape_vec((3, 3, 4), p.clone()).unwrap();
            let s = score(ta.view(), &[], pa.view(), &[]);
            let b = brute_force_ari(&t, &p);
            assert!((s.ari - b).abs() < 1e-12, "case {case}: {} vs {b}", s.ari);
        }
    }

    #[test]
    fn bond_recall_precision_area_and_merged_bonds_of_a_hand_made_case() {
        // Truth: four grains in a row, bonds 1-2 (area 1), 2-3 (area 2), 3-4 (area 4).
        // Prediction: 1 | 2+3 merged | 4, plus a spurious bond 10-30 between the outer grains.
        let t = Array3::from_shape_vec((1, 1, 8), vec![1, 1, 2, 2, 3, 3, 4, 4]).unwrap();
        let p = Array3::from_shape_vec((1, 1, 8), vec![10, 10, 20, 20, 20, 20, 30, 30]).unwrap();
        let ba = |a, b, area_m2| BondArea { a, b, area_m2 };
        let tb = [ba(1, 2, 1.0), ba(2, 3, 2.0), ba(3, 4, 4.0)];
        let pb = [ba(10, 20, 1.5), ba(20, 30, 3.0), ba(10, 30, 9.0)];
        let s = score(t.view(), &tb, p.view(), &pb);
        // Grain 3 matches 20 (tie 20 only), so 1-2 → 10-20 found (+50 %), 2-3 → 20-20 lost,
        // 3-4 → 20-30 found (−25 %): recall 2/3. Predicted 10-20 → 1-2 true, 20-30 → 2-4 (20
        // matches truth 2, the smaller id of the tie) false, 10-30 → 1-4 false: precision 1/3.
        assert!(
            (s.bond_recall - 2.0 / 3.0).abs() < 1e-12,
            "{}",
            s.bond_recall
        );
        assert!(
            (s.bond_precision - 1.0 / 3.0).abs() < 1e-12,
            "{}",
            s.bond_precision
        );
        // Median of |errors| {0.5, 0.25} and of signed {0.5, −0.25}.
        assert!((s.median_area_error - 0.375).abs() < 1e-12);
        assert!((s.median_signed_area_error - 0.125).abs() < 1e-12);
        assert_eq!(s.predicted_grains, 3);
        assert!((s.grain_count_error + 0.25).abs() < 1e-12);
        assert_eq!(
            merged_true_bonds(t.view(), &tb, p.view()),
            vec![ba(2, 3, 2.0)]
        );
    }
    #[test]
    fn ari_on_common_ice_is_the_pair_counting_ari_over_the_voxels_both_call_ice() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
        for case in 0..40 {
            let n = 3 * 4 * 4;
            let t: Vec<u32> = (0..n).map(|_| rng.gen_range(0..4)).collect();
            let p: Vec<u32> = (0..n)
                .map(|i| {
                    if rng.gen_bool(0.75) {
                        t[i] + 7
                    } else {
                        rng.gen_range(0..4)
                    }
                })
                .collect();
            let (tc, pc): (Vec<u32>, Vec<u32>) = t
                .iter()
                .zip(&p)
                .filter(|(&a, &b)| a > 0 && b > 0)
                .map(|(&a, &b)| (a, b))
                .unzip();
            let ta = Array3::from_shape_vec((3, 4, 4), t).unwrap();
            let pa = Array3::from_shape_vec((3, 4, 4), p).unwrap();
            let got = ari_on_common_ice(ta.view(), pa.view());
            let want = brute_force_ari(&tc, &pc);
            assert!((got - want).abs() < 1e-12, "case {case}: {got} vs {want}");
        }
        // Voxels only one labelling calls ice do not count: a predicted grain that spills into
        // the pore, or misses some ice, still scores 1 where both see ice.
        let t = Array3::from_shape_vec((1, 1, 6), vec![1, 1, 2, 2, 0, 3]).unwrap();
        let p = Array3::from_shape_vec((1, 1, 6), vec![5, 5, 6, 6, 6, 0]).unwrap();
        assert_eq!(ari_on_common_ice(t.view(), p.view()), 1.0);
        assert!(score(t.view(), &[], p.view(), &[]).ari < 1.0);
    }
}
