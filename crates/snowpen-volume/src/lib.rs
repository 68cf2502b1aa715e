//! Reading and writing snowpen voxel volumes: TIFF stacks, PNG slices, raw+MHD/NRRD, NPY, HDF5 (feature). (work in progress).
#![warn(missing_docs)]
