//! MB-HyperNEAT's evaluation core: everything master and workers must agree on, bit for bit.
//!
//! A CPPN [`genome`] is compiled to a straight-line [`cppn`] program,
//! queried over the domain's [`substrate`] to decode one [`brain`] per
//! module (sharing every query across modules), and run through one of the
//! four [`domain`]s under a fidelity [`profile`]; [`evaluate`] ties it
//! together. This crate does no I/O, no networking and no async: it is
//! pure, deterministic code (the wire contract is the `proto` crate).
//!
//! ```
//! use common::{Domain, Method, ProfileKind, evaluate::evaluate, sample::initial_genome};
//! let genome = initial_genome(Domain::DualTask, Method::OneModule, 7);
//! let e = evaluate(&genome, Domain::DualTask, Method::OneModule, ProfileKind::Corrected, false).unwrap();
//! assert!(e.fitness >= 1e-7 && e.fitness <= 1.0);
//! ```

pub mod brain;
pub mod brain_steps;
pub mod cppn;
pub mod domain;
pub mod evaluate;
pub mod fingerprint;
pub mod genome;
pub mod inspect;
pub mod math;
pub mod names;
pub mod profile;
pub mod rng;
pub mod sample;
pub mod scene;
pub mod scripted;
pub mod substrate;

pub use names::{Arbitration, Domain, Method, ProfileKind, UnknownName};
