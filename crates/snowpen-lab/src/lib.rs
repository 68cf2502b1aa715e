//! Research code of snowpen, kept out of the product crates: the programs that chose or checked
//! a default (`examples/diag_*`: segmentation and grain diagnostics), the penetration
//! experiments behind `docs/penetration.md` (`examples/penetration_experiments.rs`) and the
//! speed-against-error study (`examples/study.rs`, `cargo xtask study`), the configuration of the
//! reference study's run 2 as a benchmark ([`study_run2`], `cargo xtask bench study-run2`) and the validation data of
//! SnowEx pit 2S7 ([`ctan`], [`snowex`], `examples/validation_snowex.rs`).
//!
//! Nothing in the product depends on this crate; it depends on them. The library holds the
//! scaffolding its programs share.
#![warn(missing_docs)]

pub mod ctan;
pub mod segment;
pub mod snowex;
pub mod study_run2;
pub mod synth_match;
pub mod thickness;
