//! Figures and ParaView output, with no knowledge of SMP science or of the DEM.
//!
//! - [`plot`]: PNG + SVG plots with an embedded font (no system fonts needed), and the slice
//!   images of the segment and grains stages;
//! - [`vtk`]: VTU (UnstructuredGrid) snapshots and `.pvd` series, with a parser.
#![warn(missing_docs)]

pub mod error;
pub mod plot;
pub mod vtk;

pub use error::{Result, VizError};
