//! External packings keep their bonds (issue #17, item 5): in a packing whose bonded spheres
//! exactly touch, round-off puts about half of the recomputed gaps above 0; the reader's
//! round-off allowance keeps every bond, and a bond whose clumps really do not touch is lost
//! and reported.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snowpen_packing::{read_external_csv, require_all_bonds, BondCounts};
use std::fmt::Write as _;

/// One sphere `(centre [m], radius [m], clump)`.
type S = ([f64; 3], f64, u32);

/// Spheres, listed bonds `(a, b)`, and the sphere index pairs placed touching.
type Touching = (Vec<S>, Vec<(u32, u32)>, Vec<(usize, usize)>);

/// A tree of `n` one- or two-sphere clumps in a sample about 3 cm from the origin: clump k ≥ 1
/// has a sphere placed exactly touching (in exact arithmetic) a sphere of an earlier clump,
/// along a random direction; that pair of clumps is a listed bond. Returns spheres and bonds.
/// Also returns the sphere index pairs placed touching.
fn touching_packing(n: u32, seed: u64) -> Touching {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut spheres: Vec<S> = vec![([0.031, 0.027, 0.012], 1.5e-4, 0)];
    let mut bonds = Vec::new();
    let mut touching = Vec::new();
    let unit = |rng: &mut ChaCha8Rng| loop {
        let v: [f64; 3] = [
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ];
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if l > 0.1 && l <= 1.0 {
            break [v[0] / l, v[1] / l, v[2] / l];
        }
    };
    for k in 1..n {
        let ia = rng.gen_range(0..spheres.len());
        let (ca, ra, a) = spheres[ia];
        let rb = rng.gen_range(5e-5..2e-4);
        let u = unit(&mut rng);
        let d = ra + rb;
        let cb = [ca[0] + d * u[0], ca[1] + d * u[1], ca[2] + d * u[2]];
        touching.push((ia, spheres.len()));
        spheres.push((cb, rb, k));
        if rng.gen_bool(0.5) {
            // A second sphere of the clump, overlapping the first, away from the contact.
            let r2 = rb * 0.8;
            spheres.push((
                [cb[0] + rb * u[0], cb[1] + rb * u[1], cb[2] + rb * u[2]],
                r2,
                k,
            ));
        }
        bonds.push((a.min(k), a.max(k)));
    }
    bonds.sort_unstable();
    bonds.dedup();
    (spheres, bonds, touching)
}

fn gap(a: &S, b: &S) -> f64 {
    let d: f64 = (0..3)
        .map(|k| (b.0[k] - a.0[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    d - a.1 - b.1
}

fn write(dir: &std::path::Path, spheres: &[S], bonds: &[(u32, u32)]) {
    let mut s = String::from("x_m,y_m,z_m,r_m,clump\n");
    for (c, r, id) in spheres {
        writeln!(s, "{:?},{:?},{:?},{:?},{id}", c[0], c[1], c[2], r).unwrap();
    }
    std::fs::write(dir.join("spheres.csv"), s).unwrap();
    let mut b = String::from("clump_a,clump_b,area_m2\n");
    for (x, y) in bonds {
        writeln!(b, "{x},{y},1e-9").unwrap();
    }
    std::fs::write(dir.join("bonds.csv"), b).unwrap();
}

#[test]
fn exactly_touching_packing_keeps_every_bond() {
    let (spheres, bonds, touching) = touching_packing(400, 17);
    assert_eq!(bonds.len(), 399);
    // What the old rule (pairs with gap ≤ 0, gap as bonds.rs computes it) keeps: a bond
    // survives if any of its sphere pairs has a gap ≤ 0.
    let old_gap = |a: &S, b: &S| {
        let d = [b.0[0] - a.0[0], b.0[1] - a.0[1], b.0[2] - a.0[2]];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - a.1 - b.1
    };
    let lost_by_old_rule = bonds
        .iter()
        .filter(|(x, y)| {
            !spheres.iter().filter(|s| s.2 == *x).any(|a| {
                spheres
                    .iter()
                    .filter(|s| s.2 == *y)
                    .any(|b| old_gap(a, b) <= 0.0)
            })
        })
        .count();
    let frac = lost_by_old_rule as f64 / bonds.len() as f64;
    assert!(
        (0.25..0.75).contains(&frac),
        "the old rule loses {lost_by_old_rule} of {} bonds",
        bonds.len()
    );
    // The constructed touching pairs: their gaps are pure round-off, tiny against the radii.
    let largest = touching
        .iter()
        .map(|&(i, j)| gap(&spheres[i], &spheres[j]).abs())
        .fold(0.0f64, f64::max);
    assert!(
        largest > 0.0 && largest < 1e-17,
        "round-off gaps up to {largest} m"
    );
    println!(
        "old rule loses {lost_by_old_rule} of {} bonds; touching-pair gaps up to {largest:e} m",
        bonds.len()
    );

    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), &spheres, &bonds);
    let sp = dir.path().join("spheres.csv");
    let bp = dir.path().join("bonds.csv");
    let p = read_external_csv(&sp, Some(&bp), 0.0).unwrap();
    let c = BondCounts::of(&p);
    assert_eq!((c.listed, c.kept, c.lost), (399, 399, 0), "{c:?}");
    assert!(c.contacts >= c.kept && c.contacts_per_bond >= 1.0, "{c:?}");
    require_all_bonds(&p, &bp).unwrap();
    // Every kept bond's pairs join spheres of its two clumps.
    for b in &p.bonds {
        for &(i, j) in &b.sphere_pairs {
            assert_eq!(
                (p.spheres[i as usize].clump, p.spheres[j as usize].clump),
                (b.a, b.b)
            );
        }
    }
}

#[test]
fn a_bond_whose_clumps_do_not_touch_is_lost_and_reported() {
    let (mut spheres, mut bonds, _) = touching_packing(40, 5);
    // Clump 1000: 1 nm away from clump 0's first sphere — far above round-off (~1e-17 m here).
    let (c0, r0, _) = spheres[0];
    let r = 1e-4;
    spheres.push(([c0[0] + r0 + r + 1e-9, c0[1], c0[2]], r, 1000));
    bonds.push((0, 1000));
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), &spheres, &bonds);
    let sp = dir.path().join("spheres.csv");
    let bp = dir.path().join("bonds.csv");
    let p = read_external_csv(&sp, Some(&bp), 0.0).unwrap();
    assert_eq!(p.lost_bonds, vec![(0, 1000)]);
    let c = BondCounts::of(&p);
    assert_eq!(
        (c.listed, c.kept, c.lost),
        (bonds.len(), bonds.len() - 1, 1)
    );
    let e = require_all_bonds(&p, &bp).unwrap_err().to_string();
    assert!(
        e.contains("bonds.csv") && e.contains("1 of 40 listed bonds") && e.contains("(0, 1000)"),
        "{e}"
    );
    // A user tolerance covering the 1 nm gap finds it.
    let p = read_external_csv(&sp, Some(&bp), 1.5e-9).unwrap();
    assert!(p.lost_bonds.is_empty());
}
