//! Errors of the synthetic generator.

/// Everything that can go wrong when generating a synthetic sample.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SynthError {
    /// A parameter is out of its valid range.
    #[error("invalid synth parameter `{name}`: expected {expected}, found {found}")]
    InvalidParameter {
        /// Parameter name as in [`crate::SynthParams`] / [`crate::CtParams`].
        name: &'static str,
        /// What was expected (range, condition).
        expected: String,
        /// The offending value.
        found: String,
    },
    /// Random sequential addition could not reach the requested ice fraction.
    #[error(
        "could not reach density {requested_kg_m3:.1} kg/m³ by random sequential addition \
         (stopped at {reached_kg_m3:.1} kg/m³ after {attempts} placement attempts); \
         lower density_kg_m3 or raise max_overlap_fraction"
    )]
    DensityUnreachable {
        /// Requested density \[kg m⁻³\].
        requested_kg_m3: f64,
        /// Density reached when the generator gave up \[kg m⁻³\].
        reached_kg_m3: f64,
        /// Number of placement attempts made.
        attempts: u64,
    },
    /// The core volume type rejected the geometry (should not happen with checked parameters).
    #[error(transparent)]
    Volume(#[from] snowpen_core::VolumeError),
}
