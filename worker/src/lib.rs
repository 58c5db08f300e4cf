//! The MB-HyperNEAT worker library.
