//! Post-processing: SMP .pnt reader, shot-noise statistics, density/SSA parameterisations, plots, VTK output. (work in progress).
#![warn(missing_docs)]
