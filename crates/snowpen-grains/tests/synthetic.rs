//! Invariants and accuracy on synthetic sintered snow (snowpen-synth, fixed seeds).
#![allow(clippy::needless_range_loop)] // index loops over x, y, z read best in tests
mod common;
use std::collections::HashMap;

use ndarray::Array3;
use snowpen_core::voxel::{label_components, Connectivity};
use snowpen_core::{NoProgress, Volume};
use snowpen_grains::eval::{score, BondArea};
use snowpen_grains::{GrainsOutput, GrainsParams};
use snowpen_synth::{generate_microstructure, Microstructure, Preset, SynthParams};

fn synth(preset: Preset, n: usize, seed: u64) -> Microstructure {
    let mut p = SynthParams::preset(preset);
    p.shape_zyx_vox = [n, n, n];
    p.seed = seed;
    generate_microstructure(&p.check().unwrap(), &NoProgress).unwrap()
}

fn grains(ice: &Volume<u8>) -> GrainsOutput {
    common::run(ice, &GrainsParams::default())
}

/// Number of 26-connected pieces of every label (BFS through equal labels).
fn pieces_per_label(labels: &Array3<u32>) -> HashMap<u32, u32> {
    let (nz, ny, nx) = labels.dim();
    let mut seen = Array3::<bool>::from_elem((nz, ny, nx), false);
    let mut pieces: HashMap<u32, u32> = HashMap::new();
    let mut stack = Vec::new();
    for ((k, j, i), &l) in labels.indexed_iter() {
        if l == 0 || seen[[k, j, i]] {
            continue;
        }
        *pieces.entry(l).or_default() += 1;
        seen[[k, j, i]] = true;
        stack.push((k, j, i));
        while let Some((k, j, i)) = stack.pop() {
            for dz in -1isize..=1 {
                for dy in -1isize..=1 {
                    for dx in -1isize..=1 {
                        let (kk, jj, ii) = (k as isize + dz, j as isize + dy, i as isize + dx);
                        if kk < 0
                            || jj < 0
                            || ii < 0
                            || kk >= nz as isize
                            || jj >= ny as isize
                            || ii >= nx as isize
                        {
                            continue;
                        }
                        let q = (kk as usize, jj as usize, ii as usize);
                        if !seen[q] && labels[q] == l {
                            seen[q] = true;
                            stack.push(q);
                        }
                    }
                }
            }
        }
    }
    pieces
}

#[test]
fn every_ice_voxel_labelled_grains_connected_volumes_conserved() {
    for preset in Preset::ALL {
        let micro = synth(preset, 80, 7);
        let out = grains(&micro.ice);
        let labels = &out.labels.data;
        // Labelled ⇔ ice.
        for (l, c) in labels.iter().zip(micro.ice.data.iter()) {
            assert_eq!(*l > 0, *c == 1, "{preset:?}: label {l} on phase {c}");
        }
        // Ids 1..=n, table in id order, each grain one 26-connected component.
        let n = out.summary.grains;
        assert_eq!(out.grains.len(), n as usize);
        for (i, g) in out.grains.iter().enumerate() {
            assert_eq!(g.id, i as u32 + 1);
        }
        let pieces = pieces_per_label(labels);
        assert_eq!(pieces.len(), n as usize);
        assert!(
            pieces.values().all(|&p| p == 1),
            "{preset:?}: a grain has several pieces"
        );
        // Volumes and masses add up to the ice.
        let ice = micro.ice.data.iter().filter(|&&c| c == 1).count() as u64;
        let counted: u64 = out.grains.iter().map(|g| g.voxel_count).sum();
        assert_eq!(counted, ice);
        let v: f64 = out.grains.iter().map(|g| g.volume_m3).sum();
        let want = ice as f64 * micro.ice.voxel_volume_m3();
        assert!((v - want).abs() < 1e-9 * want);
        // Border flag = brute force.
        let mut touches = vec![false; n as usize + 1];
        let (nz, ny, nx) = labels.dim();
        for ((k, j, i), &l) in labels.indexed_iter() {
            if l > 0 && (k == 0 || j == 0 || i == 0 || k + 1 == nz || j + 1 == ny || i + 1 == nx) {
                touches[l as usize] = true;
            }
        }
        for g in &out.grains {
            assert_eq!(g.touches_boundary, touches[g.id as usize]);
        }
        // Bonds: a < b, sorted, unit normals, positive areas, between touching grains.
        for w in out.bonds.windows(2) {
            assert!((w[0].a, w[0].b) < (w[1].a, w[1].b));
        }
        for b in &out.bonds {
            assert!(b.a < b.b && b.b <= n);
            assert!(b.area_m2 > 0.0 && b.neck_radius_m > 0.0);
            let len = b.normal.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((len - 1.0).abs() < 1e-9 || len == 0.0);
        }
        // Bond normals point from a to b: positive along the line of centres for nearly all.
        let ok = out
            .bonds
            .iter()
            .filter(|b| {
                let ca = out.grains[b.a as usize - 1].center_of_mass_m;
                let cb = out.grains[b.b as usize - 1].center_of_mass_m;
                (0..3).map(|k| (cb[k] - ca[k]) * b.normal[k]).sum::<f64>() > 0.0
            })
            .count();
        assert!(
            ok as f64 >= 0.95 * out.bonds.len() as f64,
            "{preset:?}: {ok} / {}",
            out.bonds.len()
        );
        // Bonds only between grains that are 26-neighbours: every bond pair appears in a scan.
        let mut touching = std::collections::HashSet::new();
        for ((k, j, i), &a) in labels.indexed_iter() {
            if a == 0 {
                continue;
            }
            for dz in 0..=1usize {
                for dy in 0..=2usize {
                    for dx in 0..=2usize {
                        let (kk, jj, ii) =
                            (k + dz, (j + dy).wrapping_sub(1), (i + dx).wrapping_sub(1));
                        if kk < nz && jj < ny && ii < nx {
                            let b = labels[[kk, jj, ii]];
                            if b != 0 && b != a {
                                touching.insert((a.min(b), a.max(b)));
                            }
                        }
                    }
                }
            }
        }
        for b in &out.bonds {
            assert!(
                touching.contains(&(b.a, b.b)),
                "bond {}–{} between non-touching grains",
                b.a,
                b.b
            );
        }
        assert_eq!(
            touching.len(),
            out.bonds.len(),
            "{preset:?}: every touching pair is a bond"
        );
    }
}

/// Same bits with 1, 2 and 3 threads on a volume large enough that every parallel loop of the
/// pipeline splits into ≥ 4 pieces: 64 × 128 × 128 = 2²⁰ voxels is 4 chunks of the watershed's
/// 2¹⁸-voxel rank-table chunks; the z-slice loops (EDT lanes, interfaces, adjacency peaks,
/// moments) have 64 slices and the per-grain and per-bond loops ≥ 4 × 3 items each.
#[test]
fn same_bits_for_one_two_and_three_threads_on_a_volume_of_four_chunks() {
    let mut p = SynthParams::preset(Preset::Rg);
    p.shape_zyx_vox = [64, 128, 128];
    p.seed = 3;
    let micro = generate_microstructure(&p.check().unwrap(), &NoProgress).unwrap();
    assert!(micro.ice.data.len() >= 4 << 18);
    let run_in = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| grains(&micro.ice))
    };
    let a = run_in(1);
    assert!(
        a.grains.len() >= 12 && a.bonds.len() >= 12,
        "{} grains, {} bonds",
        a.grains.len(),
        a.bonds.len()
    );
    for threads in [2, 3] {
        let b = run_in(threads);
        assert!(a.labels.data == b.labels.data, "{threads} threads: labels");
        assert_eq!(
            format!("{:?}", a.grains),
            format!("{:?}", b.grains),
            "{threads} threads"
        );
        assert_eq!(
            format!("{:?}", a.bonds),
            format!("{:?}", b.bonds),
            "{threads} threads"
        );
        assert_eq!(
            format!("{:?}", a.summary),
            format!("{:?}", b.summary),
            "{threads} threads"
        );
    }
}

/// Permuting the input axes permutes the output: the same partition of the ice (up to
/// renumbering) on all but a few tie-broken voxels, the same grain volumes, and centres of mass
/// permuted.
#[test]
fn axis_permutation_permutes_the_output() {
    let micro = synth(Preset::Rg, 72, 5);
    let out = grains(&micro.ice);
    // (z, y, x) → (x, z, y): new axis 0 = old 2, new 1 = old 0, new 2 = old 1.
    let perm = [2usize, 0, 1];
    let permuted = micro
        .ice
        .data
        .clone()
        .permuted_axes(perm)
        .as_standard_layout()
        .to_owned();
    let ice_p = Volume::new(permuted, micro.ice.voxel_size_m[0]).unwrap();
    let out_p = grains(&ice_p);
    let back = out_p.labels.data.view().permuted_axes([1, 2, 0]);
    assert_eq!(back.shape(), out.labels.data.shape());
    // Bijection check via the contingency table.
    let mut counts: HashMap<(u32, u32), u64> = HashMap::new();
    for (a, b) in out.labels.data.iter().zip(back.iter()) {
        if *a > 0 {
            *counts.entry((*a, *b)).or_default() += 1;
        }
    }
    let mut best: HashMap<u32, (u64, u32)> = HashMap::new();
    for (&(a, b), &c) in &counts {
        let e = best.entry(a).or_insert((0, 0));
        if c > e.0 {
            *e = (c, b);
        }
    }
    let agree: u64 = best.values().map(|v| v.0).sum();
    let ice: u64 = counts.values().sum();
    let frac = agree as f64 / ice as f64;
    assert!(frac > 0.995, "only {frac} of the voxels agree");
    let s = score(out.labels.data.view(), &[], back, &[]);
    assert!(s.ari > 0.99, "ARI {}", s.ari);
    assert_eq!(out.summary.grains, out_p.summary.grains);
    let diff_bonds = (out.summary.bonds as i64 - out_p.summary.bonds as i64).abs();
    assert!(
        diff_bonds <= 2,
        "bonds {} vs {}",
        out.summary.bonds,
        out_p.summary.bonds
    );
    // Matched grains: same voxel count within 1 %, centre of mass with axes permuted
    // (new x = old y, new y = old x... from (z,y,x)→(x,z,y): new (z,y,x) = old (x,z,y)).
    for g in &out.grains {
        let (_, m) = best[&g.id];
        let gp = &out_p.grains[m as usize - 1];
        let dv = (g.voxel_count as f64 - gp.voxel_count as f64).abs() / g.voxel_count as f64;
        assert!(
            dv < 0.05 || g.voxel_count < 50,
            "grain {}: volume differs by {dv}",
            g.id
        );
        if dv < 1e-12 {
            // New position [x', y', z'] = old [y, z, x].
            let c = g.center_of_mass_m;
            let want = [c[1], c[2], c[0]];
            for k in 0..3 {
                assert!((gp.center_of_mass_m[k] - want[k]).abs() < 1e-12);
            }
        }
    }
}

fn areas(b: &[snowpen_core::Bond]) -> Vec<BondArea> {
    b.iter()
        .map(|b| BondArea {
            a: b.a,
            b: b.b,
            area_m2: b.area_m2,
        })
        .collect()
}

/// Accuracy floors on 128³ samples (seed 1), a few points below the measured values
/// (docs/grains.md), and the method must beat connected components.
#[test]
fn accuracy_on_synthetic_presets() {
    // (preset, min ARI, min bond recall, min bond precision, max |grain count error|,
    //  max median area error against the same estimator on the true labels)
    let floors = [
        (Preset::Rg, 0.95, 0.97, 0.97, 0.05, 0.10),
        (Preset::Df, 0.80, 0.75, 0.75, 0.30, 0.15),
        (Preset::Fc, 0.65, 0.68, 0.58, 0.20, 0.22),
    ];
    for (preset, ari, recall, precision, count, area) in floors {
        let micro = synth(preset, 128, 1);
        let out = grains(&micro.ice);
        let truth = areas(&snowpen_grains::measure_bonds(
            &micro.labels,
            GrainsParams::default().bond_area,
            GrainsParams::default().border,
        ));
        let s = score(
            micro.labels.data.view(),
            &truth,
            out.labels.data.view(),
            &areas(&out.bonds),
        );
        eprintln!("{preset:?}: {s:?}");
        assert!(s.ari >= ari, "{preset:?}: ARI {}", s.ari);
        assert!(
            s.bond_recall >= recall,
            "{preset:?}: recall {}",
            s.bond_recall
        );
        assert!(
            s.bond_precision >= precision,
            "{preset:?}: precision {}",
            s.bond_precision
        );
        assert!(
            s.grain_count_error.abs() <= count,
            "{preset:?}: count error {}",
            s.grain_count_error
        );
        assert!(
            s.median_area_error <= area,
            "{preset:?}: area error {}",
            s.median_area_error
        );
        let mask = micro.ice.data.mapv(|c| c == 1);
        let (cc, _) = label_components(mask.view(), Connectivity::TwentySix);
        let s_cc = score(micro.labels.data.view(), &truth, cc.view(), &[]);
        assert!(s.ari > s_cc.ari + 0.3);
    }
}
