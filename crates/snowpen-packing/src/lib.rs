//! Medial-axis sphere packing of grains with the (D, R_min) filter; bonds re-expressed on sphere pairs. (work in progress).
#![warn(missing_docs)]
