//! The MB-HyperNEAT master library.
