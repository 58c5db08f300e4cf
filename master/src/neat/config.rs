//! The NEAT parameters, typed, with the paper's values as defaults and checked on load.
//!
//! Every number is from `docs/spec/neat.md` 5.1 (and 5.5 for the operators);
//! the defaults reproduce the paper's experiments.

use common::{Domain, Method};
use serde::{Deserialize, Serialize};

/// Population of the patrol domains (`docs/spec/neat.md` 5.1).
pub const PATROL_POPULATION: usize = 500;
/// Population of the dual task and two rooms (`docs/spec/neat.md` 5.1).
pub const MAZE_POPULATION: usize = 300;
/// The largest population accepted, far above the paper's 500.
pub const MAX_POPULATION: usize = 100_000;

/// The population size of the paper for a domain.
pub fn paper_population(domain: Domain) -> usize {
    if domain.is_patrol() {
        PATROL_POPULATION
    } else {
        MAZE_POPULATION
    }
}

/// Weights of the asexual operators (`docs/spec/neat.md` 5.5). The module
/// mutation weight applies to MM methods when the gate is open.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorWeights {
    /// Connection weights (0.96).
    pub weights: f64,
    /// Add link (0.03).
    pub add_link: f64,
    /// Add node (0.01).
    pub add_node: f64,
    /// Module mutation MM(P), MM(R) or MM(D) (0.01).
    pub module: f64,
}

impl Default for OperatorWeights {
    fn default() -> Self {
        OperatorWeights {
            weights: 0.96,
            add_link: 0.03,
            add_node: 0.01,
            module: 0.01,
        }
    }
}

/// Every NEAT parameter (`docs/spec/neat.md` 5.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NeatConfig {
    /// Nominal population size N (the population is kept at exactly N).
    pub population: usize,
    /// Species count the threshold adjustment aims at, lower bound (48).
    pub target_species_min: usize,
    /// Species count the threshold adjustment aims at, upper bound (50).
    pub target_species_max: usize,
    /// Initial compatibility threshold (8.0).
    pub initial_threshold: f64,
    /// Compatibility coefficient per disjoint gene (1.0).
    pub disjoint_coefficient: f64,
    /// Compatibility coefficient per excess gene (1.0).
    pub excess_coefficient: f64,
    /// Compatibility coefficient per unit of weight difference (0.1).
    pub weight_coefficient: f64,
    /// Share of each species' target kept as elites (0.2).
    pub elitism: f64,
    /// Share of each species' best members that can be parents (0.8).
    pub selection: f64,
    /// Share of the non-elite offspring that are asexual (0.5).
    pub asexual: f64,
    /// Probability that a sexual offspring's second parent comes from the whole population (0.01).
    pub interspecies: f64,
    /// Probability of taking the less fit parent's disjoint and excess genes (0.1).
    pub combine_disjoint_excess: f64,
    /// Generations without improvement before a species stagnates (200).
    pub stagnation_age: u32,
    /// Mean-fitness factor of a stagnant species (0.01).
    pub stagnation_penalty: f64,
    /// Asexual operator weights.
    pub operators: OperatorWeights,
    /// Half the CPPN weight range: weights lie in [-1.5, 1.5].
    pub weight_range: f64,
    /// Half the range of new link weights (0.375).
    pub new_link_range: f64,
    /// Jiggle step: a jiggle adds `(2u - 1) * 0.05`.
    pub jiggle: f64,
    /// Add-link attempts before falling back to a weight mutation (5).
    pub add_link_attempts: u32,
    /// Draws of a second parent while it equals the first (5).
    pub parent_attempts: u32,
    /// Smallest threshold (0.01).
    pub min_threshold: f64,
    /// Smallest threshold step (0.1).
    pub min_threshold_delta: f64,
    /// Threshold step as a share of the threshold (0.01).
    pub threshold_delta_fraction: f64,
    /// Step growth while the count stays on the same side (1.05).
    pub threshold_delta_growth: f64,
    /// Step factor on overshoot (-0.5).
    pub threshold_delta_reversal: f64,
    /// Relative complexity change that re-speciates (0.05).
    pub complexity_tolerance: f64,
}

impl Default for NeatConfig {
    fn default() -> Self {
        NeatConfig {
            population: MAZE_POPULATION,
            target_species_min: 48,
            target_species_max: 50,
            initial_threshold: 8.0,
            disjoint_coefficient: 1.0,
            excess_coefficient: 1.0,
            weight_coefficient: 0.1,
            elitism: 0.2,
            selection: 0.8,
            asexual: 0.5,
            interspecies: 0.01,
            combine_disjoint_excess: 0.1,
            stagnation_age: 200,
            stagnation_penalty: 0.01,
            operators: OperatorWeights::default(),
            weight_range: 1.5,
            new_link_range: 0.375,
            jiggle: 0.05,
            add_link_attempts: 5,
            parent_attempts: 5,
            min_threshold: 0.01,
            min_threshold_delta: 0.1,
            threshold_delta_fraction: 0.01,
            threshold_delta_growth: 1.05,
            threshold_delta_reversal: -0.5,
            complexity_tolerance: 0.05,
        }
    }
}

/// A parameter that is out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("NEAT config: {field} = {value} is invalid ({expected})")]
pub struct ConfigError {
    /// The parameter's name.
    pub field: &'static str,
    /// Its value, as text.
    pub value: String,
    /// What is allowed.
    pub expected: &'static str,
}

impl NeatConfig {
    /// The paper's configuration for a domain (population 500 or 300).
    pub fn paper(domain: Domain) -> NeatConfig {
        NeatConfig {
            population: paper_population(domain),
            ..NeatConfig::default()
        }
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn bad(
            field: &'static str,
            value: impl ToString,
            expected: &'static str,
        ) -> Result<(), ConfigError> {
            Err(ConfigError {
                field,
                value: value.to_string(),
                expected,
            })
        }
        let unit = |field: &'static str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                bad(field, v, "a probability or share in [0, 1]")
            }
        };
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(field, v, "a finite number above 0")
            }
        };
        let non_negative = |field: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                bad(field, v, "a finite number at least 0")
            }
        };
        if self.population < 2 || self.population > MAX_POPULATION {
            return bad("population", self.population, "from 2 to 100000");
        }
        if self.target_species_min == 0 || self.target_species_min > self.target_species_max {
            return bad(
                "target_species_min",
                self.target_species_min,
                "at least 1 and at most target_species_max",
            );
        }
        if self.target_species_max > self.population {
            return bad(
                "target_species_max",
                self.target_species_max,
                "at most the population",
            );
        }
        positive("initial_threshold", self.initial_threshold)?;
        non_negative("disjoint_coefficient", self.disjoint_coefficient)?;
        non_negative("excess_coefficient", self.excess_coefficient)?;
        non_negative("weight_coefficient", self.weight_coefficient)?;
        unit("elitism", self.elitism)?;
        unit("selection", self.selection)?;
        unit("asexual", self.asexual)?;
        unit("interspecies", self.interspecies)?;
        unit("combine_disjoint_excess", self.combine_disjoint_excess)?;
        unit("stagnation_penalty", self.stagnation_penalty)?;
        if self.stagnation_age == 0 {
            return bad("stagnation_age", 0, "at least 1 generation");
        }
        let o = &self.operators;
        for (f, v) in [
            ("operators.weights", o.weights),
            ("operators.add_link", o.add_link),
            ("operators.add_node", o.add_node),
            ("operators.module", o.module),
        ] {
            non_negative(f, v)?;
        }
        if o.weights + o.add_link + o.add_node <= 0.0 {
            return bad(
                "operators",
                "all zero",
                "some operator with a weight above 0",
            );
        }
        positive("weight_range", self.weight_range)?;
        positive("new_link_range", self.new_link_range)?;
        non_negative("jiggle", self.jiggle)?;
        if self.add_link_attempts == 0 {
            return bad("add_link_attempts", 0, "at least 1");
        }
        if self.parent_attempts == 0 {
            return bad("parent_attempts", 0, "at least 1");
        }
        positive("min_threshold", self.min_threshold)?;
        positive("min_threshold_delta", self.min_threshold_delta)?;
        non_negative("threshold_delta_fraction", self.threshold_delta_fraction)?;
        positive("threshold_delta_growth", self.threshold_delta_growth)?;
        if !(self.threshold_delta_reversal.is_finite() && self.threshold_delta_reversal < 0.0) {
            return bad(
                "threshold_delta_reversal",
                self.threshold_delta_reversal,
                "a negative number",
            );
        }
        non_negative("complexity_tolerance", self.complexity_tolerance)
    }

    /// The module-mutation weight for a method (0 unless MM).
    pub fn module_weight(&self, method: Method) -> f64 {
        if method.is_module_mutation() {
            self.operators.module
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_valid() {
        let c = NeatConfig::paper(Domain::TeamPatrol);
        assert_eq!(c.population, 500);
        assert_eq!(NeatConfig::paper(Domain::DualTask).population, 300);
        assert_eq!((c.target_species_min, c.target_species_max), (48, 50));
        c.validate().unwrap();
    }

    #[test]
    fn invalid_values_are_named() {
        let c = NeatConfig {
            population: 1,
            ..NeatConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "NEAT config: population = 1 is invalid (from 2 to 100000)"
        );
        let c = NeatConfig {
            elitism: 1.5,
            ..NeatConfig::default()
        };
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("elitism = 1.5")
        );
        let c = NeatConfig {
            initial_threshold: f64::NAN,
            ..NeatConfig::default()
        };
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("initial_threshold")
        );
        let c = NeatConfig {
            target_species_min: 60,
            ..NeatConfig::default()
        };
        assert!(c.validate().is_err());
        let c = NeatConfig {
            population: 30,
            ..NeatConfig::default()
        };
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("target_species_max")
        );
    }
}
