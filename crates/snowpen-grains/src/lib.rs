//! Splitting the ice phase into grains at geometric necks; bond table and grain rigid-body properties. (work in progress).
#![warn(missing_docs)]
