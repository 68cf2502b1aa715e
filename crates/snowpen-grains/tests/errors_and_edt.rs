//! Bad input gives specific errors; the core EDT this crate depends on matches brute force.
#![allow(clippy::needless_range_loop)] // index loops over x, y, z read best in tests
mod common;
use ndarray::Array3;
use proptest::prelude::*;
use snowpen_core::voxel::{edt_squared, Outside};
use snowpen_core::{NoProgress, Volume};
use snowpen_grains::{run, GrainsError, GrainsParams};

#[test]
fn unknown_phase_code_names_the_voxel() {
    let mut data = Array3::<u8>::zeros((4, 5, 6));
    data[[2, 3, 4]] = 7;
    let v = Volume::new(data, 1e-5).unwrap();
    let err = run(&v, &GrainsParams::default().check().unwrap(), &NoProgress).unwrap_err();
    assert_eq!(
        err,
        GrainsError::UnknownPhaseCode {
            index: [2, 3, 4],
            code: 7
        }
    );
    assert!(err.to_string().contains("(z, y, x) = [2, 3, 4]"), "{err}");
}

#[test]
fn invalid_parameters_name_the_field() {
    let cases: [(GrainsParams, &str); 11] = [
        (
            GrainsParams {
                h_maxima_vox: -0.1,
                ..Default::default()
            },
            "h_maxima_vox",
        ),
        (
            GrainsParams {
                h_maxima_vox: f64::NAN,
                ..Default::default()
            },
            "h_maxima_vox",
        ),
        (
            GrainsParams {
                max_constriction_ratio: 0.0,
                ..Default::default()
            },
            "max_constriction_ratio",
        ),
        (
            GrainsParams {
                max_constriction_ratio: f64::INFINITY,
                ..Default::default()
            },
            "max_constriction_ratio",
        ),
        (
            GrainsParams {
                round_neck_max_constriction_ratio: -0.5,
                ..Default::default()
            },
            "round_neck_max_constriction_ratio",
        ),
        (
            GrainsParams {
                round_neck_max_constriction_ratio: f64::NAN,
                ..Default::default()
            },
            "round_neck_max_constriction_ratio",
        ),
        (
            GrainsParams {
                round_neck_max_area_ratio: 0.0,
                ..Default::default()
            },
            "round_neck_max_area_ratio",
        ),
        (
            GrainsParams {
                round_neck_max_area_ratio: f64::INFINITY,
                ..Default::default()
            },
            "round_neck_max_area_ratio",
        ),
        (
            GrainsParams {
                round_neck_max_volume_ratio: -1.0,
                ..Default::default()
            },
            "round_neck_max_volume_ratio",
        ),
        (
            GrainsParams {
                round_neck_max_volume_ratio: f64::INFINITY,
                ..Default::default()
            },
            "round_neck_max_volume_ratio",
        ),
        (
            GrainsParams {
                min_bond_area_vox2: -1.0,
                ..Default::default()
            },
            "min_bond_area_vox2",
        ),
    ];
    for (p, field) in cases {
        match p.check() {
            Err(GrainsError::InvalidParameter { name, .. }) => assert_eq!(name, field),
            other => panic!("{field}: expected InvalidParameter, got {other:?}"),
        }
    }
}

#[test]
fn empty_grid_is_an_error_and_no_ice_gives_empty_tables() {
    let v = Volume::new(Array3::<u8>::zeros((0, 4, 4)), 1e-5).unwrap();
    let err = run(&v, &GrainsParams::default().check().unwrap(), &NoProgress).unwrap_err();
    assert_eq!(err, GrainsError::EmptyVolume { shape: [0, 4, 4] });
    // Pore and bubbles only.
    let mut data = Array3::<u8>::zeros((5, 5, 5));
    data[[1, 1, 1]] = 2;
    let v = Volume::new(data, 1e-5).unwrap();
    let out = run(&v, &GrainsParams::default().check().unwrap(), &NoProgress).unwrap();
    assert!(out.grains.is_empty() && out.bonds.is_empty());
    assert!(out.labels.data.iter().all(|&l| l == 0));
}

#[test]
fn bubbles_are_not_ice_and_all_ice_volume_is_one_grain() {
    // Ice everywhere except a bubble (code 2) in the middle: one grain that excludes the bubble.
    let mut data = Array3::<u8>::from_elem((12, 12, 12), 1);
    data[[6, 6, 6]] = 2;
    let v = Volume::new(data, 1e-5).unwrap();
    let out = run(&v, &GrainsParams::default().check().unwrap(), &NoProgress).unwrap();
    assert_eq!(out.labels.data[[6, 6, 6]], 0);
    assert_eq!(out.summary.ice_voxels, 12 * 12 * 12 - 1);
    // Entirely ice (no pore at all): distances fall back to a pore border, still one grain.
    let v = Volume::new(Array3::<u8>::from_elem((10, 10, 10), 1), 1e-5).unwrap();
    let out = run(&v, &GrainsParams::default().check().unwrap(), &NoProgress).unwrap();
    assert_eq!(out.summary.grains, 1);
    assert!(out.grains[0].max_inscribed_radius_m.is_finite());
}

fn brute_edt2(mask: &Array3<bool>, s: [f64; 3], outside: Outside) -> Array3<f64> {
    let (nz, ny, nx) = mask.dim();
    Array3::from_shape_fn((nz, ny, nx), |(k, j, i)| {
        if !mask[[k, j, i]] {
            return 0.0;
        }
        let mut best = f64::INFINITY;
        // Background voxels, plus the virtual background ring just outside the array.
        let r = if outside == Outside::Background {
            1isize
        } else {
            0
        };
        for kk in -r..nz as isize + r {
            for jj in -r..ny as isize + r {
                for ii in -r..nx as isize + r {
                    let inside = kk >= 0
                        && jj >= 0
                        && ii >= 0
                        && kk < nz as isize
                        && jj < ny as isize
                        && ii < nx as isize;
                    let bg = if inside {
                        !mask[[kk as usize, jj as usize, ii as usize]]
                    } else {
                        true
                    };
                    if !bg {
                        continue;
                    }
                    let d = ((ii - i as isize) as f64 * s[0]).powi(2)
                        + ((jj - j as isize) as f64 * s[1]).powi(2)
                        + ((kk - k as isize) as f64 * s[2]).powi(2);
                    best = best.min(d);
                }
            }
        }
        best
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// The exact EDT of snowpen-core (used for markers, necks and radii) against brute force,
    /// isotropic and anisotropic spacing, both border modes.
    #[test]
    fn core_edt_matches_brute_force(
        bits in proptest::collection::vec(0u8..10, 7 * 6 * 5),
        sx in 0.5f64..2.0, sy in 0.5f64..2.0, sz in 0.5f64..3.0,
        iso in any::<bool>(), background in any::<bool>(),
    ) {
        // ~70 % foreground so that distances are non-trivial.
        let mask = Array3::from_shape_vec((7, 6, 5), bits.iter().map(|&b| b < 7).collect()).unwrap();
        let s = if iso { [1.0; 3] } else { [sx, sy, sz] };
        let outside = if background { Outside::Background } else { Outside::Foreground };
        let got = edt_squared(mask.view(), s, outside);
        let want = brute_edt2(&mask, s, outside);
        for (g, w) in got.iter().zip(want.iter()) {
            if w.is_infinite() {
                prop_assert!(g.is_infinite());
            } else {
                prop_assert!((*g as f64 - w).abs() <= 1e-4 * w.max(1.0), "{} vs {}", g, w);
            }
        }
    }
}
