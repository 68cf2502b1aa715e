//! Errors of the `grains` stage.

/// Everything that can go wrong in the `grains` stage.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GrainsError {
    /// A parameter is out of its valid range.
    #[error("grains parameter `{name}` = {value} is invalid: expected {expected}")]
    InvalidParameter {
        /// Field name in [`crate::GrainsParams`].
        name: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// The phases grid holds a code that is not a [`snowpen_core::Phase`].
    #[error("phases grid: voxel (z, y, x) = {index:?} holds code {code}, expected 0 (pore), 1 (ice) or 2 (bubble)")]
    UnknownPhaseCode {
        /// Voxel index `(z, y, x)`.
        index: [usize; 3],
        /// The offending code.
        code: u8,
    },
    /// The volume has more voxels than a u32 index can address.
    #[error("phases grid has {voxels} voxels; the grains stage supports at most {max} (u32 voxel indices)")]
    VolumeTooLarge {
        /// Number of voxels of the input.
        voxels: usize,
        /// Largest supported number of voxels.
        max: usize,
    },
    /// The phases grid has no voxel at all.
    #[error("phases grid is empty (shape {shape:?})")]
    EmptyVolume {
        /// Shape `(z, y, x)`.
        shape: [usize; 3],
    },
    /// A caller's distance map ([`crate::run_with_distance`]) has another shape than the phases.
    #[error("distance map has shape {shape:?}, the phases grid {expected:?}")]
    DistanceMapShape {
        /// Shape of the distance map `(z, y, x)`.
        shape: [usize; 3],
        /// Shape of the phases grid.
        expected: [usize; 3],
    },
    /// A caller's distance map is not finite, not > 0 on an ice voxel or not 0 off the ice.
    #[error("distance map: voxel (z, y, x) = {index:?} holds {value}, expected a finite value > 0 on ice and 0 elsewhere")]
    DistanceMapValue {
        /// Voxel index `(z, y, x)`.
        index: [usize; 3],
        /// The offending value.
        value: f32,
    },
}
