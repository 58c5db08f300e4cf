//! The MB-HyperNEAT master: the NEAT engine ([`neat`]) and each run's
//! state machine ([`run`]); the scheduler, gRPC services and store build on
//! them (feature `service`, on by default).

#[cfg(feature = "service")]
pub mod bench;
#[cfg(feature = "service")]
pub mod client;
pub mod evolve;
pub mod experiment;
#[cfg(feature = "service")]
pub mod genomes;
#[cfg(feature = "service")]
pub mod metrics;
pub mod neat;
#[cfg(feature = "service")]
pub mod report;
pub mod run;
#[cfg(feature = "service")]
pub mod scheduler;
#[cfg(feature = "service")]
pub mod service;
#[cfg(feature = "service")]
pub mod source;
#[cfg(feature = "service")]
pub mod standalone;
#[cfg(feature = "service")]
pub mod store;
#[cfg(feature = "service")]
pub mod wire;
