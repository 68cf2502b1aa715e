//! The snowpen driver: configuration, stage cache, stage adapters and the CLI's commands.
//!
//! The stage crates (`snowpen-volume`, `-segment`, `-grains`, `-packing`, `-dem`, `-post`) are
//! pure functions on in-memory artifacts; this crate is the only one that knows about files:
//! - [`config`]: the TOML configuration and `--set` overrides;
//! - [`artifacts`]: how each artifact is read and written in a stage directory;
//! - [`cache`]: the stage cache (keys, manifests, digests, atomic commits);
//! - [`interrupt`]: Ctrl-C handling that never cuts a commit;
//! - [`pipeline`]: the stage chain run through the cache;
//! - [`commands`]: parallel parameter sweeps, `penetrate` on an external packing, `smp` batches;
//! - [`progress`]: progress bars (one per stage, or a shared set for concurrent variants);
//!
//! The cone-penetration scene the `dem` stage and `penetrate` run is `snowpen-penetration`.
#![warn(missing_docs)]

pub mod artifacts;
pub mod cache;
pub mod commands;
pub mod config;
pub mod interrupt;
pub mod pipeline;
pub mod progress;
pub mod stages;
pub mod store;
