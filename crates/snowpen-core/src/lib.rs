//! Shared vocabulary of the snowpen pipeline.
//!
//! Every stage crate depends on this one and on nothing later in the pipeline. It holds:
//! - [`Volume`]: a 3-D voxel grid with its physical geometry (the unit of exchange between the
//!   image stages);
//! - the artifact types the stages hand to each other ([`artifacts`]);
//! - voxel geometry used by several stages ([`voxel`]): exact Euclidean distance transform,
//!   connected-component labelling, unbiased (Cauchy–Crofton) surface area;
//! - interfaces between labelled regions ([`interfaces`]): per-pair cut and rim pair counts,
//!   the one bond-area, normal, centroid and neck measurement used by all stages;
//! - [`memory`]: handing freed heap back to the operating system between the phases of a run;
//!   [`cpu`]: the CPU time of the calling thread;
//! - [`stats`]: the Student t distribution and the mean of a few realisations with its
//!   confidence interval;
//! - test support for the input fuzzing of every reader crate ([`fuzz`]) and for the
//!   interruption tests ([`hold`]: stop at a named point so a test can kill the process there).
//!
//! # Conventions (all crates follow them)
//! - Arrays are indexed `(z, y, x)` (C order, x fastest), like numpy and most µCT stacks.
//! - Physical vectors are `[x, y, z]` in metres. The centre of voxel `(k, j, i)` is at
//!   `origin_m + [(i + 0.5)·δx, (j + 0.5)·δy, (k + 0.5)·δz]`.
//! - `+z` is up: slice 0 is the bottom of the sample, gravity points to `-z`, and the probe
//!   enters from the top (largest z) moving towards `-z`.
//! - SI units internally; every public quantity carries its unit in its name or its doc.
#![warn(missing_docs)]

pub mod artifacts;
pub mod cpu;
pub mod fuzz;
pub mod hold;
pub mod interfaces;
pub mod memory;
pub mod progress;
pub mod stats;
pub mod volume;
pub mod voxel;

pub use artifacts::{bonds_csv, Bond, Clump, GrainProps, Packing, PackingBond, Sphere};
pub use progress::{NoProgress, Progress};
pub use volume::{Phase, Volume, VolumeError, VolumeView};

/// Density of ice [kg m⁻³] used throughout (same constant as snowmicropyn).
pub const ICE_DENSITY_KG_M3: f64 = 917.0;

/// Median of `values` (the mean of the two middle values for an even count; NaN sorts last by
/// `f64::total_cmp`); `None` for an empty slice. The one median of the workspace.
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn median_of_odd_even_and_empty_slices() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[-1.0]), Some(-1.0));
        assert_eq!(median(&[]), None);
        // Input order and duplicates do not matter; the input is not modified.
        let v = [5.0, 5.0, 1.0, 9.0, 5.0];
        assert_eq!(median(&v), Some(5.0));
        assert_eq!(v, [5.0, 5.0, 1.0, 9.0, 5.0]);
    }
}
