//! Assembly and running of the cone-penetration DEM scene from a packing (work in progress).
