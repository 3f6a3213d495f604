//! symmetry (in progress)
