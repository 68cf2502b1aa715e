//! Synthetic sintered snow with ground truth (ice mask, grain labels, bonds) and a three-phase CT forward model. (work in progress).
#![warn(missing_docs)]
