//! The MB-HyperNEAT master: the NEAT engine ([`neat`]) and each run's
//! state machine ([`run`]); the scheduler, gRPC services and store build on them.

pub mod cli;
pub mod evolve;
pub mod experiment;
pub mod metrics;
pub mod neat;
pub mod report;
pub mod run;
pub mod scheduler;
pub mod service;
pub mod store;
