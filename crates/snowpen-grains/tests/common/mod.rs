//! Shapes shared by the integration tests.
#![allow(dead_code)]

use ndarray::Array3;
use snowpen_core::Volume;
use snowpen_grains::{GrainsOutput, GrainsParams};

/// Phases grid (1 = ice) from a predicate on voxel-centre index coordinates `(x, y, z)`.
pub fn phases_from(
    shape: [usize; 3],
    voxel_m: f64,
    ice: impl Fn(f64, f64, f64) -> bool,
) -> Volume<u8> {
    let data = Array3::from_shape_fn((shape[0], shape[1], shape[2]), |(k, j, i)| {
        ice(i as f64, j as f64, k as f64) as u8
    });
    Volume::new(data, voxel_m).unwrap()
}

/// Distance from point `p` to the segment `a`–`b`.
pub fn dist_to_segment(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2).clamp(0.0, 1.0);
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Two balls of radius `big_r` with centres `c1`, `c2`, joined by a cylinder of radius `neck_r`
/// along the segment between the centres (index coordinates, voxels).
pub fn dumbbell(
    shape: [usize; 3],
    c1: [f64; 3],
    c2: [f64; 3],
    big_r: f64,
    neck_r: f64,
) -> Volume<u8> {
    phases_from(shape, 1e-5, |x, y, z| {
        let p = [x, y, z];
        let d1 = ((x - c1[0]).powi(2) + (y - c1[1]).powi(2) + (z - c1[2]).powi(2)).sqrt();
        let d2 = ((x - c2[0]).powi(2) + (y - c2[1]).powi(2) + (z - c2[2]).powi(2)).sqrt();
        d1 <= big_r || d2 <= big_r || dist_to_segment(p, c1, c2) <= neck_r
    })
}

pub fn run(phases: &Volume<u8>, params: &GrainsParams) -> GrainsOutput {
    snowpen_grains::run(phases, &params.check().unwrap(), &snowpen_core::NoProgress).unwrap()
}
