//! Voxel geometry shared by several stages.
//!
//! - [`edt_squared`]: exact squared Euclidean distance transform (separable, linear time,
//!   parallel over lines; anisotropic spacing allowed).
//! - [`label_components`]: connected components (6-, 18- or 26-connectivity).
//! - [`CROFTON_26`] and [`boundary_area_m2`]: unbiased surface area from the 13 undirected
//!   26-neighbour directions with Cauchy–Crofton weights (science.md §1.2), instead of face
//!   counting, which overestimates by ≈ 1.5.

// (implementation lands in the next commit; see the module docs for the contract)
