//! Energy-based segmentation of grey-level snow µCT into ice, pore liquid and air bubbles. (work in progress).
#![warn(missing_docs)]
