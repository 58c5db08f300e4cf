//! The MB-HyperNEAT master: the NEAT engine ([`neat`]) and each run's
//! state machine ([`run`]); the scheduler, gRPC services and store build on them.

pub mod evolve;
pub mod neat;
pub mod run;
