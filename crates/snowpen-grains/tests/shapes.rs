//! Analytic shapes: dumbbell necks, convex bodies, inertia of boxes and spheres.
#![allow(clippy::needless_range_loop)] // index loops over x, y, z read best in tests
mod common;
use common::*;
use snowpen_core::ICE_DENSITY_KG_M3;
use snowpen_grains::GrainsParams;
use std::f64::consts::PI;

const VOXEL_M: f64 = 1e-5;

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|x| x / n)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Two balls of radius 14 voxels, centres 44 voxels apart along `dir`, joined by a cylinder of
/// radius `r`: two grains, one bond of area πr², neck radius ≈ r, normal along the axis,
/// centroid half-way. Area within 10 % for necks along an axis, a face diagonal and a body
/// diagonal; within 20 % along the generic direction (1, 2, 3), where the plateau split of the
/// flood (breadth-first in the 26-neighbourhood) tilts the cut by a few voxels (known limitation,
/// docs/grains.md).
#[test]
fn dumbbell_splits_into_two_grains_with_neck_area_of_the_cylinder() {
    for r in [5.0, 6.0] {
        for (dir, tol) in [
            ([1.0, 0.0, 0.0], 0.10),
            ([1.0, 1.0, 0.0], 0.10),
            ([1.0, 1.0, 1.0], 0.10),
            ([1.0, 2.0, 3.0], 0.20),
        ] {
            let u = unit(dir);
            let c = [48.3, 47.6, 48.1];
            let h = 22.0;
            let c1 = [c[0] - h * u[0], c[1] - h * u[1], c[2] - h * u[2]];
            let c2 = [c[0] + h * u[0], c[1] + h * u[1], c[2] + h * u[2]];
            let ph = dumbbell([96, 96, 96], c1, c2, 14.0, r);
            let out = run(&ph, &GrainsParams::default());
            assert_eq!(out.summary.grains, 2, "r {r} dir {dir:?}");
            assert_eq!(out.bonds.len(), 1, "r {r} dir {dir:?}");
            let b = &out.bonds[0];
            let ratio = b.area_m2 / (PI * r * r * VOXEL_M * VOXEL_M);
            eprintln!(
                "r {r} dir {dir:?}: area / πr² = {ratio:.3}, neck {:.2} vox",
                b.neck_radius_m / VOXEL_M
            );
            assert!(
                (ratio - 1.0).abs() < tol,
                "r {r} dir {dir:?}: area / πr² = {ratio}"
            );
            // Raw EDT saddle: distance to the nearest pore voxel centre, ≈ r + ½ voxel.
            let neck = b.neck_radius_m / VOXEL_M;
            assert!(
                neck > r - 0.5 && neck < r + 1.5,
                "neck radius {neck} vs {r}"
            );
            // Normal along the axis, from grain a to grain b.
            let com_a = out.grains[b.a as usize - 1].center_of_mass_m;
            let com_b = out.grains[b.b as usize - 1].center_of_mass_m;
            let ab = unit([
                com_b[0] - com_a[0],
                com_b[1] - com_a[1],
                com_b[2] - com_a[2],
            ]);
            // The tilted cut along (1, 2, 3) tilts the normal by ≈ 17°.
            let min_cos = if tol > 0.1 { 0.94 } else { 0.98 };
            assert!(
                dot(b.normal, u).abs() > min_cos,
                "normal {:?} vs axis {u:?}",
                b.normal
            );
            assert!(
                dot(b.normal, ab) > 0.0,
                "normal {:?} vs a→b {ab:?}",
                b.normal
            );
            // Centroid half-way between the balls (voxel centres sit at index + 0.5).
            let mid = c.map(|v| (v + 0.5) * VOXEL_M);
            let off = [
                b.centroid_m[0] - mid[0],
                b.centroid_m[1] - mid[1],
                b.centroid_m[2] - mid[2],
            ];
            let off_len = dot(off, off).sqrt() / VOXEL_M;
            // Along (1, 2, 3) the digital ridge is not flat and the cut lands ≈ 4 voxels off.
            let max_off = if tol > 0.1 { 5.0 } else { 2.0 };
            assert!(
                off_len < max_off,
                "r {r} dir {dir:?}: centroid {off_len} voxels off"
            );
            // The two grains are the two halves: equal volumes within 2 %.
            let (va, vb) = (out.grains[0].volume_m3, out.grains[1].volume_m3);
            let max_dv = if tol > 0.1 { 0.08 } else { 0.02 };
            assert!((va - vb).abs() < max_dv * va.max(vb), "volumes {va} {vb}");
        }
    }
}

/// A convex ellipsoid (any orientation, prolate, oblate, triaxial) is one grain without bonds.
#[test]
fn convex_ellipsoids_are_never_split() {
    let cases = [
        ([20.0, 12.0, 8.0], [0.3, 0.5, 0.8]),
        ([20.0, 12.0, 8.0], [1.0, 0.0, 0.0]),
        ([22.0, 7.0, 7.0], [0.6, -0.2, 0.7]),
        ([22.0, 7.0, 7.0], [0.0, 0.0, 1.0]),
        ([16.0, 16.0, 6.0], [0.2, 0.9, -0.4]),
        ([12.0, 11.0, 10.0], [0.5, 0.5, 0.5]),
    ];
    for (axes, dir) in cases {
        // Orthonormal frame with first axis `dir`.
        let e1 = unit(dir);
        let t = if e1[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let e2 = unit([
            e1[1] * t[2] - e1[2] * t[1],
            e1[2] * t[0] - e1[0] * t[2],
            e1[0] * t[1] - e1[1] * t[0],
        ]);
        let e3 = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let c = [32.2, 31.7, 32.4];
        let ph = phases_from([64, 64, 64], VOXEL_M, |x, y, z| {
            let p = [x - c[0], y - c[1], z - c[2]];
            let (a, b, cc) = (
                dot(p, e1) / axes[0],
                dot(p, e2) / axes[1],
                dot(p, e3) / axes[2],
            );
            a * a + b * b + cc * cc <= 1.0
        });
        let out = run(&ph, &GrainsParams::default());
        assert_eq!(
            out.summary.grains, 1,
            "ellipsoid {axes:?} along {dir:?}: {:?}",
            out.summary
        );
        assert!(out.bonds.is_empty());
    }
}

fn check_frame(axes: [[f64; 3]; 3]) {
    for a in 0..3 {
        for b in 0..3 {
            let d = dot(axes[a], axes[b]);
            let want = if a == b { 1.0 } else { 0.0 };
            assert!((d - want).abs() < 1e-9, "axes not orthonormal: {axes:?}");
        }
    }
    let [x, y, z] = axes;
    let cross = [
        x[1] * y[2] - x[2] * y[1],
        x[2] * y[0] - x[0] * y[2],
        x[0] * y[1] - x[1] * y[0],
    ];
    assert!(
        dot(cross, z) > 0.999_999,
        "frame not right-handed: {axes:?}"
    );
}

/// A voxelised axis-aligned box is exactly a box: mass, centre and inertia (with each voxel's
/// own cube inertia) match the analytic box to rounding.
#[test]
fn inertia_of_an_axis_aligned_box_is_exact() {
    let (lx, ly, lz) = (20usize, 12usize, 8usize);
    let (x0, y0, z0) = (5usize, 7usize, 9usize);
    let ph = phases_from([32, 32, 32], VOXEL_M, |x, y, z| {
        let (x, y, z) = (x as usize, y as usize, z as usize);
        (x0..x0 + lx).contains(&x) && (y0..y0 + ly).contains(&y) && (z0..z0 + lz).contains(&z)
    });
    let out = run(&ph, &GrainsParams::default());
    assert_eq!(out.grains.len(), 1);
    let g = &out.grains[0];
    let (a, b, c) = (
        lx as f64 * VOXEL_M,
        ly as f64 * VOXEL_M,
        lz as f64 * VOXEL_M,
    );
    let m = ICE_DENSITY_KG_M3 * a * b * c;
    assert!((g.mass_kg - m).abs() < 1e-12 * m);
    let want_com = [
        (x0 as f64 + lx as f64 / 2.0) * VOXEL_M,
        (y0 as f64 + ly as f64 / 2.0) * VOXEL_M,
        (z0 as f64 + lz as f64 / 2.0) * VOXEL_M,
    ];
    for k in 0..3 {
        assert!((g.center_of_mass_m[k] - want_com[k]).abs() < 1e-15);
    }
    let want = [
        m * (b * b + c * c) / 12.0,
        m * (a * a + c * c) / 12.0,
        m * (a * a + b * b) / 12.0,
    ];
    for k in 0..3 {
        assert!(
            (g.inertia_kg_m2[k][k] - want[k]).abs() < 1e-9 * want[k],
            "I{k}{k}"
        );
        for l in 0..3 {
            if l != k {
                assert!(g.inertia_kg_m2[k][l].abs() < 1e-12 * want[0]);
            }
        }
    }
    // Principal moments ascending: Izz (smallest: a, b largest) … Ixx.
    let mut sorted = want;
    sorted.sort_by(f64::total_cmp);
    for k in 0..3 {
        assert!((g.principal_moments_kg_m2[k] - sorted[k]).abs() < 1e-9 * sorted[k]);
    }
    // Smallest moment about the long edge (x).
    assert!(g.principal_axes[0][0].abs() > 1.0 - 1e-9);
    check_frame(g.principal_axes);
    assert!(!g.touches_boundary);
    assert!(
        (g.max_inscribed_radius_m - 4.0 * VOXEL_M).abs() < 1e-12,
        "{}",
        g.max_inscribed_radius_m
    );
}

/// A voxelised ball of radius 15 voxels: isotropic inertia 2/5 M R² within 1 % (R from its
/// voxel volume); a rotated box: smallest principal axis along its long edge.
#[test]
fn inertia_of_a_voxelised_ball_and_a_rotated_box() {
    let c = [24.3, 23.8, 24.1];
    let ph = phases_from([48, 48, 48], VOXEL_M, |x, y, z| {
        (x - c[0]).powi(2) + (y - c[1]).powi(2) + (z - c[2]).powi(2) <= 15.0 * 15.0
    });
    let out = run(&ph, &GrainsParams::default());
    assert_eq!(out.grains.len(), 1);
    let g = &out.grains[0];
    let r_eq = (3.0 * g.volume_m3 / (4.0 * PI)).cbrt();
    let want = 0.4 * g.mass_kg * r_eq * r_eq;
    for k in 0..3 {
        let rel = (g.principal_moments_kg_m2[k] - want) / want;
        assert!(rel.abs() < 0.01, "moment {k}: {rel}");
    }
    let com = c.map(|v| (v + 0.5) * VOXEL_M);
    for k in 0..3 {
        assert!((g.center_of_mass_m[k] - com[k]).abs() < 0.05 * VOXEL_M);
    }
    check_frame(g.principal_axes);

    let long = unit([1.0, 2.0, 2.0]);
    let t = unit([2.0, -1.0, 0.0]);
    let w = [
        long[1] * t[2] - long[2] * t[1],
        long[2] * t[0] - long[0] * t[2],
        long[0] * t[1] - long[1] * t[0],
    ];
    let c = [32.0, 32.0, 32.0];
    let ph = phases_from([64, 64, 64], VOXEL_M, |x, y, z| {
        let p = [x - c[0], y - c[1], z - c[2]];
        dot(p, long).abs() <= 20.0 && dot(p, t).abs() <= 8.0 && dot(p, w).abs() <= 5.0
    });
    let out = run(&ph, &GrainsParams::default());
    assert_eq!(out.grains.len(), 1, "{:?}", out.summary);
    let g = &out.grains[0];
    assert!(
        dot(g.principal_axes[0], long).abs() > 0.999,
        "{:?}",
        g.principal_axes
    );
    assert!(
        dot(g.principal_axes[1], t).abs() > 0.995,
        "{:?}",
        g.principal_axes
    );
    check_frame(g.principal_axes);
    // Analytic box moments (2a = 40, 2b = 16, 2c = 10 voxels) within 3 % (digitisation).
    let m = g.mass_kg;
    let (a, b, cc) = (40.0 * VOXEL_M, 16.0 * VOXEL_M, 10.0 * VOXEL_M);
    let want = [
        m * (b * b + cc * cc) / 12.0,
        m * (a * a + cc * cc) / 12.0,
        m * (a * a + b * b) / 12.0,
    ];
    for k in 0..3 {
        let rel = (g.principal_moments_kg_m2[k] - want[k]) / want[k];
        assert!(rel.abs() < 0.03, "moment {k}: {rel}");
    }
}

/// Anisotropic voxels (δz = 2 δx): the same physical dumbbell (balls of radius 140 µm, neck
/// radius 50 µm along x) still gives two grains, a bond of area πr² within 15 % and the physical
/// neck radius.
#[test]
fn anisotropic_voxels_give_the_physical_dumbbell() {
    let (dx, dz) = (1e-5, 2e-5);
    let (big, neck) = (140e-6, 50e-6);
    let c = [480e-6, 470e-6, 475e-6];
    let h = 220e-6;
    let data = ndarray::Array3::from_shape_fn((48, 96, 96), |(k, j, i)| {
        let p = [
            (i as f64 + 0.5) * dx,
            (j as f64 + 0.5) * dx,
            (k as f64 + 0.5) * dz,
        ];
        let d1 = ((p[0] - c[0] + h).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
        let d2 = ((p[0] - c[0] - h).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
        let axis = ((p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
        let inside_neck = (p[0] - c[0]).abs() <= h && axis <= neck;
        (d1 <= big || d2 <= big || inside_neck) as u8
    });
    let ph = snowpen_core::Volume::with_geometry(data, [dx, dx, dz], [0.0; 3]).unwrap();
    let out = run(&ph, &GrainsParams::default());
    assert_eq!(out.summary.grains, 2, "{:?}", out.summary);
    assert_eq!(out.bonds.len(), 1);
    let b = &out.bonds[0];
    let ratio = b.area_m2 / (PI * neck * neck);
    eprintln!(
        "anisotropic: area / πr² = {ratio:.3}, neck {:.1} µm",
        b.neck_radius_m * 1e6
    );
    assert!((ratio - 1.0).abs() < 0.15, "area / πr² = {ratio}");
    assert!(
        (b.neck_radius_m - neck).abs() < 1.5 * dx,
        "neck {}",
        b.neck_radius_m
    );
    assert!(b.normal[0] > 0.98, "normal {:?}", b.normal);
    let v: f64 = out.grains.iter().map(|g| g.volume_m3).sum();
    let ice = ph.data.iter().filter(|&&c| c == 1).count() as f64 * dx * dx * dz;
    assert!((v - ice).abs() < 1e-9 * ice);
}

/// Half-thickness of the bodies of the round-neck test [voxels]: two bumps of 10.0 along x
/// (at x = 25 and 55) with a waist of 9.3 between them (x = 40), 9.3 at the ends too.
fn waisted(x: f64) -> f64 {
    9.65 - 0.35 * (2.0 * PI * (x - 10.0) / 30.0).cos()
}

/// The round-neck rule tells a neck from a cut across a flat ridge by its shape alone. A rod
/// and a plate with the same thickness profile along x (two bumps of half-thickness 10 with a
/// 9.3 waist: constriction ratio ≈ (9.3 + ½) / (10 + ½) ≈ 0.93 on the raw distance map, above
/// c_t = 0.9): the rod's waist is a disc (area ≈ π r_n², a neck between fused bodies), the plate's
/// a strip 80 voxels wide and 19 thick (area ≈ 5 π r_n²). With c_t = 0.9 alone both merge into
/// one grain; with the round-neck rule (c_r = 1, k = 1, no volume condition) the rod splits at
/// its waist into two grains of equal size and the plate stays one grain.
#[test]
fn round_neck_rule_keeps_a_round_waist_and_merges_a_strip() {
    let rod = phases_from([32, 32, 80], VOXEL_M, |x, y, z| {
        (10.0..=70.0).contains(&x) && (y - 15.6).hypot(z - 15.4) <= waisted(x)
    });
    let plate = phases_from([32, 100, 80], VOXEL_M, |x, y, z| {
        (10.0..=70.0).contains(&x) && (10.0..=90.0).contains(&y) && (z - 15.4).abs() <= waisted(x)
    });
    let round = GrainsParams {
        round_neck_max_constriction_ratio: 1.0,
        round_neck_max_area_ratio: 1.0,
        round_neck_max_volume_ratio: 0.0,
        ..GrainsParams::default()
    };
    let plain = GrainsParams {
        max_constriction_ratio: 2.0,
        ..GrainsParams::default()
    };
    let ratio_only = GrainsParams {
        round_neck_max_constriction_ratio: 0.0,
        ..GrainsParams::default()
    };
    for (name, ph) in [("rod", &rod), ("plate", &plate)] {
        let w = run(ph, &plain);
        let d = run(ph, &ratio_only);
        let r = run(ph, &round);
        eprintln!(
            "{name}: plain watershed {} grains, c_t alone {}, round-neck rule {}; plain bonds: {:?}",
            w.summary.grains,
            d.summary.grains,
            r.summary.grains,
            w.bonds
                .iter()
                .map(|b| (
                    b.neck_radius_m / VOXEL_M,
                    b.area_m2 / (PI * (b.neck_radius_m).powi(2))
                ))
                .collect::<Vec<_>>()
        );
        assert!(
            w.summary.grains >= 2,
            "{name}: the watershed must see the waist"
        );
        assert_eq!(
            d.summary.grains, 1,
            "{name}: c_t = 0.9 alone merges the waist"
        );
    }
    let r = run(&rod, &round);
    assert_eq!(r.summary.grains, 2, "rod: round waist kept");
    assert_eq!(r.bonds.len(), 1);
    let (va, vb) = (r.grains[0].voxel_count, r.grains[1].voxel_count);
    assert!(
        (va as f64 / vb as f64 - 1.0).abs() < 0.05,
        "rod halves {va} / {vb}"
    );
    let b = &r.bonds[0];
    // The waist at x = 40: centroid there, area ≈ π (9.3)².
    assert!(
        (b.centroid_m[0] / VOXEL_M - 40.0).abs() < 1.5,
        "{:?}",
        b.centroid_m
    );
    let area = b.area_m2 / (PI * 9.3 * 9.3 * VOXEL_M * VOXEL_M);
    assert!((area - 1.0).abs() < 0.1, "rod waist area / π 9.3² = {area}");
    assert_eq!(run(&plate, &round).summary.grains, 1, "plate: strip merged");
}

/// The volume condition of the round-neck rule. Two balls of radius 10 voxels with centres 9
/// apart (along x, and along (1, 1, 1)) meet at a round neck of radius √(10² − 4.5²) = 8.93
/// (constriction ratio on the raw distance map ≈ 0.93): each half is ≈ 0.8 of the ball of its
/// inscribed radius, so with m = 1.5 the rule keeps the neck (two grains, the cut in the
/// mid-plane, area ≈ π 8.93²) where c_t = 0.9 alone merges. The waisted rod of the test above
/// has halves of ≈ π 9.65² · 30 / ((4/3) π 10.5³) = 1.8 balls: with m = 1.5 it merges.
#[test]
fn round_neck_rule_volume_condition_keeps_fused_balls_and_merges_a_long_rod() {
    let rule = GrainsParams {
        round_neck_max_constriction_ratio: 0.95,
        round_neck_max_area_ratio: 2.0,
        round_neck_max_volume_ratio: 1.5,
        ..GrainsParams::default()
    };
    // Tolerances (cut offset [voxels], area): the oblique plateau split lands off the middle
    // (known limitation, docs/grains.md): 1.2 voxels and +27 % area along (1, 1, 1).
    for (dir, off, tol) in [([1.0, 0.0, 0.0], 1.0, 0.1), ([1.0, 1.0, 1.0], 1.5, 0.3)] {
        let u = unit(dir);
        let c = [24.3, 23.8, 24.1];
        let c1 = [c[0] - 4.5 * u[0], c[1] - 4.5 * u[1], c[2] - 4.5 * u[2]];
        let c2 = [c[0] + 4.5 * u[0], c[1] + 4.5 * u[1], c[2] + 4.5 * u[2]];
        let balls = phases_from([48, 48, 48], VOXEL_M, |x, y, z| {
            let d =
                |q: [f64; 3]| ((x - q[0]).powi(2) + (y - q[1]).powi(2) + (z - q[2]).powi(2)).sqrt();
            d(c1) <= 10.0 || d(c2) <= 10.0
        });
        let ratio_only = GrainsParams {
            round_neck_max_constriction_ratio: 0.0,
            ..GrainsParams::default()
        };
        assert_eq!(
            run(&balls, &ratio_only).summary.grains,
            1,
            "{dir:?}: c_t = 0.9 alone merges the fused balls"
        );
        let out = run(&balls, &rule);
        assert_eq!(
            out.summary.grains, 2,
            "{dir:?}: round neck between compact halves kept"
        );
        let b = &out.bonds[0];
        let mid = (0..3)
            .map(|a| (b.centroid_m[a] / VOXEL_M - c[a]) * u[a])
            .sum::<f64>();
        assert!(
            mid.abs() < off,
            "{dir:?}: cut {mid} voxels off the mid-plane"
        );
        let area = b.area_m2 / (PI * (100.0 - 20.25) * VOXEL_M * VOXEL_M);
        assert!((area - 1.0).abs() < tol, "{dir:?}: area / π 8.93² = {area}");
    }
    let rod = phases_from([32, 32, 80], VOXEL_M, |x, y, z| {
        (10.0..=70.0).contains(&x) && (y - 15.6).hypot(z - 15.4) <= waisted(x)
    });
    let rule = GrainsParams {
        round_neck_max_constriction_ratio: 1.0,
        round_neck_max_area_ratio: 1.0,
        round_neck_max_volume_ratio: 1.5,
        ..GrainsParams::default()
    };
    assert_eq!(
        run(&rod, &rule).summary.grains,
        1,
        "rod halves are not compact"
    );
}
