//! Packing of hand-built shapes with known answers: a ball, a capsule, a dumbbell of two grains.

use ndarray::Array3;
use snowpen_core::{Bond, NoProgress, Volume};
use snowpen_packing::rigid::grain_props_from_labels;
use snowpen_packing::{run, DeletionRule, PackingInput, PackingOutput, PackingParams};

const VOX: f64 = 1e-5;

/// Labels of one voxelised ball (voxel centres within `r` of `c`, voxel units) with label 1.
fn ball_labels(n: usize, c: [f64; 3], r: f64) -> Volume<u32> {
    let data = Array3::from_shape_fn((n, n, n), |(k, j, i)| {
        let d2 = (i as f64 + 0.5 - c[0]).powi(2)
            + (j as f64 + 0.5 - c[1]).powi(2)
            + (k as f64 + 0.5 - c[2]).powi(2);
        u32::from(d2 <= r * r)
    });
    Volume::new(data, VOX).unwrap()
}

fn pack(labels: &Volume<u32>, bonds: &[Bond], params: PackingParams) -> PackingOutput {
    let grains = grain_props_from_labels(labels).unwrap();
    let input = PackingInput {
        labels,
        grains: &grains,
        bonds,
    };
    run(&input, &params.check().unwrap(), &NoProgress).unwrap()
}

fn params(d: f64, r_min_vox: f64) -> PackingParams {
    PackingParams {
        deletion_rate: d,
        r_min_vox,
        ..PackingParams::default()
    }
}

fn with_rule(rule: DeletionRule, d: f64, r_min_vox: f64) -> PackingParams {
    PackingParams {
        rule,
        ..params(d, r_min_vox)
    }
}

#[test]
fn voxelised_ball_gives_one_sphere_of_its_radius() {
    // Radius 9.3 voxels, centre off the grid. With medial margin 0 and D = 0 every medial ball is
    // kept: the digital ball has many (its centre region plus digitisation spurs near the
    // surface). Nested rule, D = 1: every ball whose centre lies inside the largest ball is
    // deleted; the surface spurs (r < 3, centres just outside the largest ball) go with
    // R_min = 3. Coverage rule, D = 1: only the first ball of the greedy order (the one covering
    // most voxels, the central one) is kept, at any R_min.
    let r = 9.3;
    let c = [15.2, 14.7, 15.6];
    let labels = ball_labels(32, c, r);
    let all = pack(
        &labels,
        &[],
        PackingParams {
            medial_margin_vox: 0.0,
            ..params(0.0, 0.0)
        },
    );
    assert!(
        all.packing.spheres.len() > 10,
        "medial set of a digital ball is not a single point"
    );
    for p in [
        with_rule(DeletionRule::Nested, 1.0, 3.0),
        with_rule(DeletionRule::Coverage, 1.0, 0.0),
        PackingParams {
            medial_margin_vox: 0.0,
            ..with_rule(DeletionRule::Nested, 1.0, 3.0)
        },
        PackingParams {
            medial_margin_vox: 0.0,
            ..with_rule(DeletionRule::Coverage, 1.0, 0.0)
        },
    ] {
        let d = p.deletion_rate;
        let out = pack(&labels, &[], p);
        assert_eq!(out.packing.spheres.len(), 1, "D = {d}");
        let s = out.packing.spheres[0];
        assert!(
            (s.radius_m / VOX - r).abs() <= 1.0,
            "radius {} vox",
            s.radius_m / VOX
        );
        for (x, want) in s.center_m.iter().zip(c) {
            assert!((x / VOX - want).abs() <= 1.0, "centre {:?}", s.center_m);
        }
        // Clump properties come from the voxels: mass = 917 × voxel count × δ³.
        let n = labels.data.iter().filter(|&&l| l == 1).count() as f64;
        assert!((out.packing.clumps[0].mass_kg - 917.0 * n * VOX.powi(3)).abs() < 1e-15);
    }
}

#[test]
fn capsule_gives_a_chain_along_its_axis() {
    // Capsule of radius 5 along x from x = 8 to x = 40 (axis at y = z = 10.5 voxel units).
    let (nx, n) = (50, 22);
    let data = Array3::from_shape_fn((n, n, nx), |(k, j, i)| {
        let x = (i as f64 + 0.5).clamp(8.0, 40.0);
        let d2 = (i as f64 + 0.5 - x).powi(2)
            + (j as f64 + 0.5 - 11.0).powi(2)
            + (k as f64 + 0.5 - 11.0).powi(2);
        u32::from(d2 <= 25.0)
    });
    let labels = Volume::new(data, VOX).unwrap();
    for (rule, d) in [
        (DeletionRule::Nested, 0.5),
        (DeletionRule::Nested, 0.8),
        (DeletionRule::Nested, 0.9),
        (DeletionRule::Coverage, 0.8),
    ] {
        let out = pack(&labels, &[], with_rule(rule, d, 3.0));
        let s = &out.packing.spheres;
        assert!(
            s.len() >= 3,
            "a 32-voxel-long capsule of radius 5 needs a chain, got {}",
            s.len()
        );
        // All centres on the axis (±1 voxel) and radius ≈ 5.
        for sp in s {
            let (y, z) = (sp.center_m[1] / VOX, sp.center_m[2] / VOX);
            assert!(
                (y - 11.0).abs() <= 1.0 && (z - 11.0).abs() <= 1.0,
                "off axis: {y}, {z}"
            );
            assert!((sp.radius_m / VOX - 5.0).abs() <= 1.0);
        }
        let mut xs: Vec<f64> = s.iter().map(|sp| sp.center_m[0] / VOX).collect();
        xs.sort_by(f64::total_cmp);
        if rule == DeletionRule::Nested {
            // The chain spans the axis: end spheres near the two caps, gaps ≤ 2·D·r (+ 1 voxel)
            // (every deleted axis ball lies within D·r of a kept one).
            assert!(
                xs[0] <= 8.0 + d * 6.0 + 1.0 && *xs.last().unwrap() >= 40.0 - d * 6.0 - 1.0,
                "{xs:?}"
            );
            for w in xs.windows(2) {
                assert!(
                    w[1] - w[0] <= 2.0 * d * 6.0 + 1.0,
                    "gap {} at D = {d}: {xs:?}",
                    w[1] - w[0]
                );
            }
        } else {
            // Coverage: the kept balls overlap in a chain (connected) that spans most of the axis.
            assert!(*xs.last().unwrap() - xs[0] >= 20.0, "{xs:?}");
        }
        assert!(out.report.disconnected_grains.is_empty());
    }
}

/// Two balls of radius 7 (centres 20 apart along x) joined by a cylinder of radius 3; grain 1 is
/// x < 25, grain 2 is x ≥ 25 (x in voxel units). Returns labels and the bond.
fn dumbbell() -> (Volume<u32>, Bond) {
    let (nx, n) = (50, 22);
    let data = Array3::from_shape_fn((n, n, nx), |(k, j, i)| {
        let (x, y, z) = (i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5);
        let r2 = (y - 11.0).powi(2) + (z - 11.0).powi(2);
        let in_ball = |cx: f64| (x - cx).powi(2) + r2 <= 49.0;
        let in_neck = (15.0..=35.0).contains(&x) && r2 <= 9.0;
        if in_ball(15.0) || in_ball(35.0) || in_neck {
            if x < 25.0 {
                1
            } else {
                2
            }
        } else {
            0
        }
    });
    let labels = Volume::new(data, VOX).unwrap();
    let area = std::f64::consts::PI * 9.0 * VOX * VOX;
    let bond = Bond {
        a: 1,
        b: 2,
        area_m2: area,
        centroid_m: [25.0 * VOX, 11.0 * VOX, 11.0 * VOX],
        normal: [1.0, 0.0, 0.0],
        neck_radius_m: 3.0 * VOX,
    };
    (labels, bond)
}

#[test]
fn dumbbell_bond_is_covered_by_pairs_at_the_neck() {
    let (labels, bond) = dumbbell();
    for (d, r_min) in [(0.0, 1.0), (0.5, 2.0), (0.8, 2.0), (0.9, 1.0), (1.0, 1.0)] {
        let out = pack(&labels, std::slice::from_ref(&bond), params(d, r_min));
        let p = &out.packing;
        assert_eq!(
            out.report.bond_coverage, 1.0,
            "D = {d}, R_min = {r_min}: lost {:?}",
            p.lost_bonds
        );
        assert_eq!(p.bonds.len(), 1);
        let b = &p.bonds[0];
        assert_eq!((b.a, b.b, b.area_m2), (1, 2, bond.area_m2));
        for &(i, j) in &b.sphere_pairs {
            let (si, sj) = (p.spheres[i as usize], p.spheres[j as usize]);
            assert_eq!((si.clump, sj.clump), (1, 2), "pair ordered (a, b)");
            // Pairs sit at the neck (x ≈ 25) and touch within the tolerance.
            let gap = ((0..3)
                .map(|a| (si.center_m[a] - sj.center_m[a]).powi(2))
                .sum::<f64>())
            .sqrt()
                - si.radius_m
                - sj.radius_m;
            assert!(gap <= 0.5 * VOX + 1e-12);
            for s in [si, sj] {
                assert!(
                    (s.center_m[0] / VOX - 25.0).abs() < 8.0,
                    "pair far from the neck: {s:?}"
                );
            }
        }
    }
    // With a zero-size tolerance and spheres shrunk by half a voxel they are at best tangent:
    // the bond may be lost, and then it is reported, never silently dropped.
    let strict = PackingParams {
        bond_tolerance_vox: 0.0,
        radius_shrink_vox: 0.9,
        ..params(0.9, 2.0)
    };
    let out = pack(&labels, std::slice::from_ref(&bond), strict);
    assert_eq!(out.packing.bonds.len() + out.packing.lost_bonds.len(), 1);
    assert_eq!(out.report.lost_bonds, out.packing.lost_bonds);
}

#[test]
fn bad_inputs_are_specific_errors() {
    let (labels, bond) = dumbbell();
    let grains = grain_props_from_labels(&labels).unwrap();
    let ok = PackingParams::default().check().unwrap();
    let err = |g: &[snowpen_core::GrainProps], b: &[Bond], l: &Volume<u32>| {
        run(
            &PackingInput {
                labels: l,
                grains: g,
                bonds: b,
            },
            &ok,
            &NoProgress,
        )
        .unwrap_err()
        .to_string()
    };
    let mut swapped = bond.clone();
    std::mem::swap(&mut swapped.a, &mut swapped.b);
    assert!(err(&grains, &[swapped], &labels).contains("expected a < b"));
    let mut ghost = bond.clone();
    ghost.b = 7;
    assert!(err(&grains, &[ghost], &labels).contains("grain/clump 7"));
    assert!(err(&grains[..1], &[], &labels).contains("label 2 occurs"));
    let aniso = Volume::with_geometry(labels.data.clone(), [1e-5, 1e-5, 2e-5], [0.0; 3]).unwrap();
    assert!(err(&grains, &[], &aniso).contains("isotropic"));
    let bad = PackingParams {
        deletion_rate: 1.5,
        ..PackingParams::default()
    };
    assert!(bad
        .check()
        .unwrap_err()
        .to_string()
        .contains("`deletion_rate` = 1.5"));
    let bad = PackingParams {
        r_min_vox: f64::NAN,
        ..PackingParams::default()
    };
    assert!(bad.check().unwrap_err().to_string().contains("r_min_vox"));
}
