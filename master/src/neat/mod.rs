//! NEAT over CPPN genomes with the MB-HyperNEAT extensions, exactly as `docs/spec/neat.md` specifies.
//!
//! [`config`] holds the parameters, [`mutate`] the asexual operators
//! (including module mutation), [`crossover`] sexual reproduction,
//! [`speciate`] compatibility and species, [`index`] genome ids to list
//! places, and [`population`] the generation loop of `docs/spec/neat.md`
//! 5.4. Every draw comes from the run's own generator, in the order of
//! `docs/spec/neat.md` 5.2.

pub mod config;
pub mod crossover;
pub mod index;
pub mod mutate;
pub mod population;
pub mod speciate;
