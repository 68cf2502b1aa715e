//! Progress reporting for long stage computations, without printing from library crates.

/// Receives progress from a long-running computation; implemented by the CLI (progress bars).
///
/// Implementations must be cheap and thread-safe: `advance` may be called from rayon workers.
pub trait Progress: Sync {
    /// A phase named `stage` starts, with `total` units of work (0 if unknown).
    fn begin(&self, stage: &str, total: u64);
    /// `n` more units of work are done.
    fn advance(&self, n: u64);
    /// A short status beside the bar (e.g. the depth reached); replaces the previous one.
    fn status(&self, _text: &str) {}
    /// A line the user should read (e.g. a cost estimate), printed above the bars.
    fn note(&self, _text: &str) {}
}

/// A [`Progress`] that ignores everything (tests, library use).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn begin(&self, _stage: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
}
