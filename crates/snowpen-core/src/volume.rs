//! The voxel grid type shared by all image stages, and its borrowed form.

use ndarray::{Array3, ArrayView3};
use serde::{Deserialize, Serialize};

/// Errors about a volume's geometry or contents (not about files: see `snowpen-volume`).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VolumeError {
    /// A voxel size was zero, negative, NaN or infinite.
    #[error("voxel size must be finite and > 0, got {0:?} m")]
    BadVoxelSize([f64; 3]),
    /// Two volumes that must agree in shape do not.
    #[error("shape mismatch: expected (z, y, x) = {expected:?}, got {got:?}")]
    ShapeMismatch {
        /// Expected shape `(z, y, x)`.
        expected: [usize; 3],
        /// Actual shape `(z, y, x)`.
        got: [usize; 3],
    },
    /// A crop box lies (partly) outside the volume or is empty.
    #[error("crop box start {start:?} size {size:?} (z, y, x) does not fit in a volume of shape {shape:?}")]
    BadCrop {
        /// Start index `(z, y, x)`.
        start: [usize; 3],
        /// Size `(z, y, x)`.
        size: [usize; 3],
        /// Volume shape `(z, y, x)`.
        shape: [usize; 3],
    },
}

/// A 3-D voxel grid with its physical geometry.
///
/// `data` is indexed `(z, y, x)`; `voxel_size_m` and `origin_m` are `[x, y, z]` in metres
/// (see the crate docs for the voxel-centre convention).
#[derive(Debug, Clone, PartialEq)]
pub struct Volume<T> {
    /// Voxel values, indexed `(z, y, x)`, C order.
    pub data: Array3<T>,
    /// Edge lengths of one voxel `[δx, δy, δz]` in metres.
    pub voxel_size_m: [f64; 3],
    /// Position of the corner of voxel (0, 0, 0) `[x, y, z]` in metres.
    pub origin_m: [f64; 3],
}

impl<T> Volume<T> {
    /// Wraps an array with an isotropic voxel size [m] and a zero origin.
    pub fn new(data: Array3<T>, voxel_size_m: f64) -> Result<Self, VolumeError> {
        Self::with_geometry(data, [voxel_size_m; 3], [0.0; 3])
    }

    /// Wraps an array with a full geometry (voxel size `[δx, δy, δz]` and origin `[x, y, z]`, m).
    pub fn with_geometry(
        data: Array3<T>,
        voxel_size_m: [f64; 3],
        origin_m: [f64; 3],
    ) -> Result<Self, VolumeError> {
        check_voxel_size(voxel_size_m)?;
        Ok(Self {
            data,
            voxel_size_m,
            origin_m,
        })
    }

    /// Shape `(z, y, x)`.
    pub fn shape(&self) -> [usize; 3] {
        shape3(self.data.shape())
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when the volume has no voxel.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The voxel edge [m] if the grid is isotropic (relative difference below 1e-9), else `None`.
    pub fn isotropic_voxel_m(&self) -> Option<f64> {
        isotropic(self.voxel_size_m)
    }

    /// The volume borrowed: same geometry, the data as a view.
    pub fn view(&self) -> VolumeView<'_, T> {
        VolumeView {
            data: self.data.view(),
            voxel_size_m: self.voxel_size_m,
            origin_m: self.origin_m,
        }
    }

    /// Volume of one voxel [m³].
    pub fn voxel_volume_m3(&self) -> f64 {
        self.voxel_size_m.iter().product()
    }

    /// Centre `[x, y, z]` [m] of voxel `(k, j, i)` = `(z, y, x)` index.
    pub fn voxel_center_m(&self, k: usize, j: usize, i: usize) -> [f64; 3] {
        let [dx, dy, dz] = self.voxel_size_m;
        let [ox, oy, oz] = self.origin_m;
        [
            ox + (i as f64 + 0.5) * dx,
            oy + (j as f64 + 0.5) * dy,
            oz + (k as f64 + 0.5) * dz,
        ]
    }

    /// Same geometry, other contents (for stage outputs aligned with their input).
    pub fn map_like<U>(&self, data: Array3<U>) -> Result<Volume<U>, VolumeError> {
        if data.shape() != self.data.shape() {
            let s = data.shape();
            return Err(VolumeError::ShapeMismatch {
                expected: self.shape(),
                got: [s[0], s[1], s[2]],
            });
        }
        Ok(Volume {
            data,
            voxel_size_m: self.voxel_size_m,
            origin_m: self.origin_m,
        })
    }
}

/// Refuses a voxel edge that is not a positive finite length (the check of every geometry).
fn check_voxel_size(voxel_size_m: [f64; 3]) -> Result<(), VolumeError> {
    if voxel_size_m.iter().any(|v| !v.is_finite() || *v <= 0.0) {
        return Err(VolumeError::BadVoxelSize(voxel_size_m));
    }
    Ok(())
}

/// `(z, y, x)` of a 3-D array's shape slice.
fn shape3(s: &[usize]) -> [usize; 3] {
    [s[0], s[1], s[2]]
}

fn isotropic([a, b, c]: [f64; 3]) -> Option<f64> {
    let close = |p: f64, q: f64| (p - q).abs() <= 1e-9 * p.abs().max(q.abs());
    (close(a, b) && close(a, c)).then_some(a)
}

/// A [`Volume`] over borrowed data (another volume's, or memory a caller owns, such as a numpy
/// array), so that a stage can read it without a copy. Same conventions as [`Volume`].
#[derive(Debug, Clone)]
pub struct VolumeView<'a, T> {
    /// Voxel values, indexed `(z, y, x)` (any strides).
    pub data: ArrayView3<'a, T>,
    /// Edge lengths of one voxel `[δx, δy, δz]` in metres.
    pub voxel_size_m: [f64; 3],
    /// Position of the corner of voxel (0, 0, 0) `[x, y, z]` in metres.
    pub origin_m: [f64; 3],
}

impl<'a, T> VolumeView<'a, T> {
    /// Wraps a view with a full geometry (voxel size `[δx, δy, δz]` and origin `[x, y, z]`, m).
    pub fn with_geometry(
        data: ArrayView3<'a, T>,
        voxel_size_m: [f64; 3],
        origin_m: [f64; 3],
    ) -> Result<Self, VolumeError> {
        check_voxel_size(voxel_size_m)?;
        Ok(Self {
            data,
            voxel_size_m,
            origin_m,
        })
    }

    /// Shape `(z, y, x)`.
    pub fn shape(&self) -> [usize; 3] {
        shape3(self.data.shape())
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when the volume has no voxel.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The voxel edge [m] if the grid is isotropic (relative difference below 1e-9), else `None`.
    pub fn isotropic_voxel_m(&self) -> Option<f64> {
        isotropic(self.voxel_size_m)
    }

    /// Volume of one voxel [m³].
    pub fn voxel_volume_m3(&self) -> f64 {
        self.voxel_size_m.iter().product()
    }

    /// An owned volume of the same geometry with other contents (for stage outputs).
    pub fn map_like<U>(&self, data: Array3<U>) -> Result<Volume<U>, VolumeError> {
        if data.shape() != self.data.shape() {
            let s = data.shape();
            return Err(VolumeError::ShapeMismatch {
                expected: self.shape(),
                got: [s[0], s[1], s[2]],
            });
        }
        Volume::with_geometry(data, self.voxel_size_m, self.origin_m)
    }
}

impl<T: Clone> Volume<T> {
    /// Copies out the sub-volume starting at index `start` `(z, y, x)` with `size` `(z, y, x)`;
    /// the origin moves so that physical positions are preserved.
    pub fn crop(&self, start: [usize; 3], size: [usize; 3]) -> Result<Volume<T>, VolumeError> {
        let shape = self.shape();
        let fits = (0..3).all(|a| size[a] > 0 && start[a] + size[a] <= shape[a]);
        if !fits {
            return Err(VolumeError::BadCrop { start, size, shape });
        }
        let view = self.data.slice(ndarray::s![
            start[0]..start[0] + size[0],
            start[1]..start[1] + size[1],
            start[2]..start[2] + size[2]
        ]);
        let [dx, dy, dz] = self.voxel_size_m;
        let [ox, oy, oz] = self.origin_m;
        Ok(Volume {
            data: view.to_owned(),
            voxel_size_m: self.voxel_size_m,
            origin_m: [
                ox + start[2] as f64 * dx,
                oy + start[1] as f64 * dy,
                oz + start[0] as f64 * dz,
            ],
        })
    }
}

/// Phase labels of the `phases` artifact (u8 per voxel).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Phase {
    /// Pore space, filled by the impregnation liquid (1-chloronaphthalene) or air in dry samples.
    Pore = 0,
    /// Ice.
    Ice = 1,
    /// Trapped air bubble inside the impregnated pore space.
    Bubble = 2,
}

impl Phase {
    /// The u8 code stored in the `phases` grid.
    pub const fn code(self) -> u8 {
        self as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_moves_origin_and_keeps_values() {
        let data = Array3::from_shape_fn((4, 5, 6), |(k, j, i)| (k * 100 + j * 10 + i) as u32);
        let v = Volume::with_geometry(data, [1e-5, 2e-5, 3e-5], [1.0, 2.0, 3.0]).unwrap();
        let c = v.crop([1, 2, 3], [2, 2, 2]).unwrap();
        assert_eq!(c.data[[0, 0, 0]], 123);
        assert_eq!(c.data[[1, 1, 1]], 234);
        // Physical centre of the cropped voxel equals the original one.
        assert_eq!(c.voxel_center_m(0, 0, 0), v.voxel_center_m(1, 2, 3));
        assert!(v.crop([3, 0, 0], [2, 1, 1]).is_err());
        assert!(v.crop([0, 0, 0], [0, 1, 1]).is_err());
    }

    #[test]
    fn rejects_bad_voxel_size() {
        let d = Array3::<u8>::zeros((1, 1, 1));
        assert!(Volume::new(d.clone(), 0.0).is_err());
        assert!(Volume::new(d.clone(), f64::NAN).is_err());
        assert!(Volume::new(d, -1.0).is_err());
    }

    #[test]
    fn isotropy() {
        let d = Array3::<u8>::zeros((1, 1, 1));
        assert_eq!(
            Volume::new(d.clone(), 1e-5).unwrap().isotropic_voxel_m(),
            Some(1e-5)
        );
        let a = Volume::with_geometry(d, [1e-5, 1e-5, 2e-5], [0.0; 3]).unwrap();
        assert_eq!(a.isotropic_voxel_m(), None);
    }
}
