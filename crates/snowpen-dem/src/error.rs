//! Error type of the DEM crate.

use thiserror::Error;

/// Everything that can go wrong when building or running a DEM state.
#[derive(Debug, Error)]
pub enum DemError {
    /// A parameter is out of its domain.
    #[error("invalid DEM parameter `{field}`: expected {expected}, found {found}")]
    InvalidParameter {
        /// Field name.
        field: &'static str,
        /// What was expected.
        expected: &'static str,
        /// What was found.
        found: String,
    },
    /// A body, sphere, wall or probe description is invalid.
    #[error("invalid {what} #{index}: {problem}")]
    InvalidInput {
        /// Kind of item ("clump", "sphere", "bond", "wall", "probe").
        what: &'static str,
        /// Index of the offending item.
        index: usize,
        /// What is wrong with it.
        problem: String,
    },
    /// The requested time step exceeds the stability limit.
    #[error("time step {dt_s:e} s exceeds the critical step {critical_s:e} s: {diagnosis}")]
    TimeStepAboveStabilityLimit {
        /// Requested step [s].
        dt_s: f64,
        /// Critical step [s].
        critical_s: f64,
        /// Likely cause and fix.
        diagnosis: String,
    },
    /// The watchdog stopped a run that blew up.
    #[error("run stopped at step {step} (t = {time_s:e} s): {symptom}. Likely cause: {diagnosis}")]
    BlowUp {
        /// Step count when stopped.
        step: u64,
        /// Simulated time when stopped [s].
        time_s: f64,
        /// What was observed.
        symptom: String,
        /// Likely cause and fix.
        diagnosis: String,
    },
    /// Checkpoint (de)serialisation failed.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
}
