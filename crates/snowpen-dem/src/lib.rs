//! Discrete-element core: rigid clumps of spheres, cohesive-frictional contacts, walls and kinematic probes. (work in progress).
#![warn(missing_docs)]
