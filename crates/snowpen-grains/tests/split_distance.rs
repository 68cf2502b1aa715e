//! `run_with_distance`: the splitter on a caller's distance map.
mod common;
use common::{dumbbell, phases_from};
use ndarray::Array3;
use snowpen_core::voxel::{edt_squared, Outside};
use snowpen_core::NoProgress;
use snowpen_grains::{run, run_with_distance, GrainsError, GrainsParams};

const VOXEL_M: f64 = 1e-5;

/// Given the stage's own distance map (exact EDT, outside = ice), the output is bit for bit that
/// of `run`, on a dumbbell and on an irregular cluster of overlapping balls.
#[test]
fn own_edt_gives_the_output_of_run() {
    let balls = [
        ([10.0, 12.0, 11.0], 6.5),
        ([18.0, 14.0, 12.0], 5.0),
        ([14.0, 22.0, 15.0], 7.0),
        ([25.0, 24.0, 20.0], 4.5),
        ([22.0, 11.0, 24.0], 6.0),
    ];
    let cluster = phases_from([36, 34, 32], VOXEL_M, |x, y, z| {
        balls
            .iter()
            .any(|(c, r)| (x - c[0]).powi(2) + (y - c[1]).powi(2) + (z - c[2]).powi(2) <= r * r)
    });
    let bell = dumbbell(
        [40, 40, 64],
        [20.0, 20.0, 16.0],
        [20.0, 20.0, 46.0],
        10.0,
        4.0,
    );
    let p = GrainsParams::default().check().unwrap();
    for ph in [cluster, bell] {
        let mask = ph.data.mapv(|c| c == 1);
        let d2 = edt_squared(mask.view(), [1.0; 3], Outside::Foreground);
        let a = run(&ph, &p, &NoProgress).unwrap();
        let b = run_with_distance(&ph, d2.view(), &p, &NoProgress).unwrap();
        assert!(a.summary.grains >= 2, "the test shapes split");
        assert_eq!(a.labels.data, b.labels.data);
        assert_eq!(a.bonds, b.bonds);
        assert_eq!(a.grains, b.grains);
        assert_eq!(a.summary, b.summary);
    }
}

/// A convex box is one grain on its EDT; a map with two peaks and a saddle in the mid-plane
/// splits it there: two halves of equal voxel count, one bond with neck radius = √(map at the
/// saddle), and each half's inscribed radius still from the box's exact EDT.
#[test]
fn a_caller_map_with_a_saddle_splits_a_box_at_it() {
    let (nz, ny, nx) = (12, 12, 24);
    let ph = phases_from([nz, ny, nx], VOXEL_M, |x, y, z| {
        (1.0..=22.0).contains(&x) && (1.0..=10.0).contains(&y) && (1.0..=10.0).contains(&z)
    });
    let p = GrainsParams::default().check().unwrap();
    let whole = run(&ph, &p, &NoProgress).unwrap();
    assert_eq!(whole.summary.grains, 1);
    // Ice x = 1..=22: saddle between x = 11 and 12 (distance 1.5 from the mid-plane 11.5 → map
    // value (1 + 0.5)² there), peaks at the ends (x = 1 and 22: (1 + 10.5)²).
    let d2 = Array3::from_shape_fn((nz, ny, nx), |(k, j, i)| {
        if ph.data[[k, j, i]] == 1 {
            let d = 1.0 + (i as f32 - 11.5).abs();
            d * d
        } else {
            0.0
        }
    });
    let out = run_with_distance(&ph, d2.view(), &p, &NoProgress).unwrap();
    assert_eq!(out.summary.grains, 2);
    assert_eq!(out.grains[0].voxel_count, 11 * 10 * 10);
    assert_eq!(out.grains[1].voxel_count, 11 * 10 * 10);
    for ((k, j, i), &l) in out.labels.data.indexed_iter() {
        if ph.data[[k, j, i]] == 1 {
            assert_eq!(l, if i <= 11 { 1 } else { 2 }, "voxel ({k}, {j}, {i})");
        }
    }
    assert_eq!(out.bonds.len(), 1);
    assert!((out.bonds[0].neck_radius_m / VOXEL_M - 1.5).abs() < 1e-6);
    assert!(
        (out.bonds[0].normal[0] - 1.0).abs() < 1e-9,
        "normal along +x"
    );
    // Inscribed radius from the box's EDT: 5 voxels to the nearest pore (a 10-voxel section).
    for g in &out.grains {
        assert!((g.max_inscribed_radius_m / VOXEL_M - 5.0).abs() < 1e-6);
    }
}

#[test]
fn a_bad_distance_map_is_refused_with_the_voxel() {
    let ph = phases_from([6, 6, 6], VOXEL_M, |x, _, _| x < 3.0);
    let p = GrainsParams::default().check().unwrap();
    let good = ph.data.mapv(|c| c as f32);
    let wrong_shape = Array3::<f32>::zeros((6, 6, 5));
    assert_eq!(
        run_with_distance(&ph, wrong_shape.view(), &p, &NoProgress).unwrap_err(),
        GrainsError::DistanceMapShape {
            shape: [6, 6, 5],
            expected: [6, 6, 6]
        }
    );
    for (idx, value) in [
        ([1, 2, 4], 1.0f32), // > 0 on a pore voxel
        ([3, 0, 1], 0.0),    // 0 on an ice voxel
        ([0, 5, 2], -1.0),
        ([2, 2, 2], f32::NAN),
        ([4, 1, 0], f32::INFINITY),
    ] {
        let mut d2 = good.clone();
        d2[idx] = value;
        let err = run_with_distance(&ph, d2.view(), &p, &NoProgress).unwrap_err();
        match err {
            GrainsError::DistanceMapValue { index, value: v } => {
                assert_eq!(index, idx);
                assert!(v.to_bits() == value.to_bits());
            }
            other => panic!("expected DistanceMapValue, got {other:?}"),
        }
        assert!(err.to_string().contains("(z, y, x)"));
    }
}
