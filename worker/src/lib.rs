//! The MB-HyperNEAT worker: stateless evaluation of CPPN genomes.
//!
//! [`eval`] evaluates one genome file for a person checking it by hand;
//! [`bench`] measures evaluation speed on deterministic sample genomes.
//! The master connection (lease loop, thread pool) builds on the same
//! `common::evaluate` call.

pub mod bench;
pub mod connect;
pub mod eval;
