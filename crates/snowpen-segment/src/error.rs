//! Errors of the segmentation stage.

use snowpen_core::VolumeError;

/// Everything that can go wrong in [`crate::run`] or [`crate::otsu_baseline`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SegmentError {
    /// A parameter is out of its valid range.
    #[error("segment parameter `{name}`: {problem}")]
    BadParameter {
        /// Field name in `SegmentParams` (dotted for nested fields).
        name: &'static str,
        /// What was expected and what was found.
        problem: String,
    },
    /// The input volume has no voxel.
    #[error("input volume is empty (shape {shape:?}); nothing to segment")]
    EmptyVolume {
        /// Shape `(z, y, x)`.
        shape: [usize; 3],
    },
    /// Every voxel has the same grey value: there is no contrast to segment.
    #[error(
        "input volume is constant (every voxel has grey value {value}); no phase contrast to segment"
    )]
    ConstantVolume {
        /// The single grey value.
        value: f64,
    },
    /// A float volume holds NaN or ±inf.
    #[error("input volume has a non-finite grey value ({value}) at voxel (z, y, x) = {index:?}")]
    NonFiniteGrey {
        /// The offending value.
        value: f32,
        /// Its index `(z, y, x)`.
        index: [usize; 3],
    },
    /// The Crofton weights of the interface term need cubic voxels.
    #[error(
        "segmentation needs an isotropic voxel size (Cauchy–Crofton weights), got [δx, δy, δz] = {0:?} m"
    )]
    AnisotropicVoxels([f64; 3]),
    /// A geometry problem reported by `snowpen-core`.
    #[error(transparent)]
    Volume(#[from] VolumeError),
}
