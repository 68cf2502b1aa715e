//! The snowpen driver: configuration, stage cache and the CLI's commands (work in progress).
#![warn(missing_docs)]

pub mod scene;
