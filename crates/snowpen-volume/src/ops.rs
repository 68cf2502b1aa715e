//! Operations on whole volumes: stacking along z (cropping is `Volume::crop` in core).

use crate::error::{Result, VolumeIoError};
use crate::sample::{alloc_zeroed, Sample};
use crate::Volume;

/// Stacks volumes along z (the first one at the bottom), allocating the result once.
///
/// All parts must have the same (y, x) shape and the same voxel size (relative tolerance
/// 1e-9); the result takes the first part's origin.
pub fn stack_z<T: Sample>(parts: &[&Volume<T>]) -> Result<Volume<T>> {
    let first = parts
        .first()
        .ok_or_else(|| VolumeIoError::Geometry("stack_z: no volumes to stack".into()))?;
    let [_, ny, nx] = first.shape();
    let mut nz = 0;
    for (i, p) in parts.iter().enumerate() {
        let [pz, py, px] = p.shape();
        if (py, px) != (ny, nx) {
            return Err(VolumeIoError::Geometry(format!(
                "stack_z: part {i} has (y, x) = ({py}, {px}) but part 0 has ({ny}, {nx})"
            )));
        }
        let close = (0..3).all(|a| {
            let (u, v) = (p.voxel_size_m[a], first.voxel_size_m[a]);
            (u - v).abs() <= 1e-9 * u.abs().max(v.abs())
        });
        if !close {
            return Err(VolumeIoError::Geometry(format!(
                "stack_z: part {i} has voxel size {:?} m but part 0 has {:?} m",
                p.voxel_size_m, first.voxel_size_m
            )));
        }
        nz += pz;
    }
    let mut data = alloc_zeroed::<T>(std::path::Path::new("stack_z"), [nz, ny, nx])?;
    let mut z = 0;
    for p in parts {
        let pz = p.shape()[0];
        data.slice_mut(ndarray::s![z..z + pz, .., ..])
            .assign(&p.data);
        z += pz;
    }
    Ok(Volume {
        data,
        voxel_size_m: first.voxel_size_m,
        origin_m: first.origin_m,
    })
}
