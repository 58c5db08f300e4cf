//! Experiment specifications: the TOML a user submits, validated into runs.
//!
//! ```toml
//! name = "smoke"
//! seed = 1
//! domains = ["dual_task"]
//! methods = ["MT", "1M"]
//! runs = 2                 # replicates per domain and method
//! generations = 10
//! profile = "corrected"    # optional: corrected (default) or original
//! population = 100         # optional: overrides the paper's 500 / 300
//! stop_at_fitness = 1.0    # optional: a run ends when its champion reaches it
//! [neat]                   # optional: any NeatConfig field
//! target_species_min = 8
//! ```

use common::{Domain, Method, ProfileKind};
use serde::{Deserialize, Serialize};

use crate::neat::config::{MAX_POPULATION, NeatConfig};
use crate::run::Run;

/// Most runs one experiment may create (the paper's grid is 960).
pub const MAX_RUNS: usize = 100_000;
/// Most generations one run may have.
pub const MAX_GENERATIONS: u32 = 1_000_000;
/// Most replicates per domain and method.
pub const MAX_REPLICATES: u32 = 10_000;

/// The TOML form.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// A name for people.
    pub name: String,
    /// The experiment seed; each run's generator is derived from it.
    pub seed: u64,
    /// Domains (team_patrol, lone_patrol, dual_task, two_rooms).
    pub domains: Vec<Domain>,
    /// Methods (1M, SPG, MT, 2M, 3M, MMP, MMR, MMD).
    pub methods: Vec<Method>,
    /// Replicates per domain and method.
    pub runs: u32,
    /// Generations per run.
    pub generations: u32,
    /// Evaluation profile.
    #[serde(default)]
    pub profile: ProfileKind,
    /// Population override (default: 500 patrol, 300 otherwise).
    #[serde(default)]
    pub population: Option<usize>,
    /// Stop a run when its champion reaches this fitness.
    #[serde(default)]
    pub stop_at_fitness: Option<f64>,
    /// NEAT parameter overrides.
    #[serde(default)]
    pub neat: Option<toml::Table>,
}

/// One run an experiment creates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunPlan {
    /// Domain.
    pub domain: Domain,
    /// Method.
    pub method: Method,
    /// Replicate number, from 0.
    pub replicate: u32,
    /// The run generator's seed.
    pub seed: u64,
    /// NEAT parameters (population included).
    pub config: NeatConfig,
    /// Generations.
    pub generations: u32,
    /// Profile.
    pub profile: ProfileKind,
    /// Early stop.
    pub stop_at_fitness: Option<f64>,
}

/// What is wrong with an experiment file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// Not TOML, or not the experiment shape.
    #[error("experiment TOML: {0}")]
    Toml(String),
    /// A value out of range.
    #[error("experiment field {field}: {message}")]
    Field {
        field: &'static str,
        message: String,
    },
}

fn field(field: &'static str, message: impl Into<String>) -> SpecError {
    SpecError::Field {
        field,
        message: message.into(),
    }
}

impl ExperimentSpec {
    /// Parses and validates TOML text.
    pub fn parse(text: &str) -> Result<ExperimentSpec, SpecError> {
        let spec: ExperimentSpec =
            toml::from_str(text).map_err(|e| SpecError::Toml(e.to_string()))?;
        spec.plan()?;
        Ok(spec)
    }

    /// The runs, in order: domain, method, replicate.
    pub fn plan(&self) -> Result<Vec<RunPlan>, SpecError> {
        if self.name.trim().is_empty() || self.name.len() > 200 {
            return Err(field("name", "must be 1 to 200 characters"));
        }
        if self.domains.is_empty() {
            return Err(field("domains", "must name at least one domain"));
        }
        if self.methods.is_empty() {
            return Err(field("methods", "must name at least one method"));
        }
        let dup = |v: &[String]| v.iter().enumerate().any(|(i, x)| v[..i].contains(x));
        if dup(&self
            .domains
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>())
        {
            return Err(field("domains", "lists a domain twice"));
        }
        if dup(&self
            .methods
            .iter()
            .map(|m| m.to_string())
            .collect::<Vec<_>>())
        {
            return Err(field("methods", "lists a method twice"));
        }
        if self.runs == 0 || self.runs > MAX_REPLICATES {
            return Err(field(
                "runs",
                format!("is {}; must be 1 to {MAX_REPLICATES}", self.runs),
            ));
        }
        if self.generations == 0 || self.generations > MAX_GENERATIONS {
            return Err(field(
                "generations",
                format!("is {}; must be 1 to {MAX_GENERATIONS}", self.generations),
            ));
        }
        let total = self.domains.len() * self.methods.len() * self.runs as usize;
        if total > MAX_RUNS {
            return Err(field(
                "runs",
                format!("the experiment would create {total} runs, more than {MAX_RUNS}"),
            ));
        }
        if let Some(p) = self.population
            && !(2..=MAX_POPULATION).contains(&p)
        {
            return Err(field(
                "population",
                format!("is {p}; must be 2 to {MAX_POPULATION}"),
            ));
        }
        if let Some(s) = self.stop_at_fitness
            && !s.is_finite()
        {
            return Err(field("stop_at_fitness", "must be a finite number"));
        }
        let mut plans = Vec::with_capacity(total);
        for &domain in &self.domains {
            let config = self.config_for(domain)?;
            for &method in &self.methods {
                for replicate in 0..self.runs {
                    plans.push(RunPlan {
                        domain,
                        method,
                        replicate,
                        seed: Run::seed_for(self.seed, domain, method, replicate),
                        config: config.clone(),
                        generations: self.generations,
                        profile: self.profile,
                        stop_at_fitness: self.stop_at_fitness,
                    });
                }
            }
        }
        Ok(plans)
    }

    /// The NEAT parameters for a domain: the paper's, the population
    /// override (with the species target scaled as the original's
    /// `N/10 - 2 .. N/10` when N is below 500 and not set explicitly), then
    /// the `[neat]` table.
    fn config_for(&self, domain: Domain) -> Result<NeatConfig, SpecError> {
        let mut base = NeatConfig::paper(domain);
        if let Some(p) = self.population {
            base.population = p;
            if p < 500 {
                base.target_species_max = (p / 10).max(1);
                base.target_species_min = (p / 10).saturating_sub(2).max(1);
            }
        }
        if let Some(over) = &self.neat {
            let mut table =
                toml::Table::try_from(&base).map_err(|e| SpecError::Toml(e.to_string()))?;
            for (k, v) in over {
                table.insert(k.clone(), v.clone());
            }
            base = toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| field("neat", e.message().to_string()))?;
        }
        base.validate().map_err(|e| field("neat", e.to_string()))?;
        Ok(base)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = "name = \"t\"\nseed = 3\ndomains = [\"dual_task\", \"lone_patrol\"]\nmethods = [\"MT\", \"2M\"]\nruns = 2\ngenerations = 5\n";

    #[test]
    fn a_valid_spec_plans_its_runs() {
        let s = ExperimentSpec::parse(OK).unwrap();
        let p = s.plan().unwrap();
        assert_eq!(p.len(), 8);
        assert_eq!(p[0].config.population, 300);
        assert_eq!(p[4].config.population, 500);
        assert_eq!(p[0].profile, ProfileKind::Corrected);
        assert_ne!(p[0].seed, p[1].seed);
    }

    #[test]
    fn bad_specs_say_which_field() {
        let cases = [
            ("name = 1", "experiment TOML"),
            (
                &OK.replace("runs = 2", "runs = 0"),
                "experiment field runs: is 0",
            ),
            (&OK.replace("\"MT\"", "\"4M\""), "unknown variant `4M`"),
            (&OK.replace("dual_task", "dual"), "unknown variant `dual`"),
            (
                &format!("{OK}population = 10000000\n"),
                "experiment field population",
            ),
            (&format!("{OK}colour = 3\n"), "unknown field `colour`"),
            (
                &format!("{OK}[neat]\nelitism = 2.0\n"),
                "elitism = 2 is invalid",
            ),
            (&format!("{OK}[neat]\nbogus = 2.0\n"), "bogus"),
            (
                &OK.replace("generations = 5", "generations = 0"),
                "generations",
            ),
        ];
        for (text, want) in cases {
            let e = ExperimentSpec::parse(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
    }

    #[test]
    fn every_limit_is_accepted_at_and_refused_beyond() {
        let spec = |domains: &str, methods: &str, runs: u32, extra: &str| {
            format!(
                "name = \"t\"\nseed = 1\ndomains = [{domains}]\nmethods = [{methods}]\nruns = {runs}\n\
                 generations = 5\n{extra}"
            )
        };
        let one = |runs: u32, extra: &str| spec("\"dual_task\"", "\"MT\"", runs, extra);
        let all_domains = "\"team_patrol\", \"lone_patrol\", \"dual_task\", \"two_rooms\"";
        let all_methods = "\"1M\", \"SPG\", \"MT\", \"2M\", \"3M\", \"MMP\", \"MMR\", \"MMD\"";
        // 4 x 8 x 3125 = MAX_RUNS.
        let per_cell = (MAX_RUNS / 32) as u32;
        let cases: Vec<(String, Option<&str>)> = vec![
            (one(MAX_REPLICATES, ""), None),
            (one(MAX_REPLICATES + 1, ""), Some("experiment field runs")),
            (spec(all_domains, all_methods, per_cell, ""), None),
            (
                spec(all_domains, all_methods, per_cell + 1, ""),
                Some("more than 100000"),
            ),
            (
                one(1, "").replace(
                    "generations = 5",
                    &format!("generations = {MAX_GENERATIONS}"),
                ),
                None,
            ),
            (
                one(1, "").replace(
                    "generations = 5",
                    &format!("generations = {}", MAX_GENERATIONS + 1),
                ),
                Some("experiment field generations"),
            ),
            (one(1, &format!("population = {MAX_POPULATION}\n")), None),
            (
                one(1, &format!("population = {}\n", MAX_POPULATION + 1)),
                Some("population"),
            ),
            (one(1, "population = 2\n"), None),
            (one(1, "population = 1\n"), Some("population")),
            (
                one(1, "").replace("name = \"t\"", &format!("name = \"{}\"", "n".repeat(200))),
                None,
            ),
            (
                one(1, "").replace("name = \"t\"", &format!("name = \"{}\"", "n".repeat(201))),
                Some("experiment field name"),
            ),
            (
                one(1, "").replace("name = \"t\"", "name = \"  \""),
                Some("experiment field name"),
            ),
            (one(1, "stop_at_fitness = nan\n"), Some("stop_at_fitness")),
            (one(1, "stop_at_fitness = inf\n"), Some("stop_at_fitness")),
            (one(1, "seed = 1\n"), Some("duplicate key")),
            (spec("", "\"MT\"", 1, ""), Some("domains")),
            (
                spec("\"dual_task\", \"dual_task\"", "\"MT\"", 1, ""),
                Some("twice"),
            ),
            (
                spec("\"dual_task\"", "\"MT\", \"MT\"", 1, ""),
                Some("twice"),
            ),
            (
                one(1, "").replace("seed = 1", "seed = -1"),
                Some("experiment TOML"),
            ),
        ];
        for (text, want) in &cases {
            match (ExperimentSpec::parse(text), want) {
                (Ok(_), None) => {}
                (Err(e), Some(w)) => assert!(e.to_string().contains(w), "{e} lacks {w:?}"),
                (Ok(_), Some(w)) => panic!("accepted, expected an error with {w:?}"),
                (Err(e), None) => panic!("refused at the limit: {e}"),
            }
        }
    }

    #[test]
    fn a_small_population_scales_the_species_target() {
        let s = ExperimentSpec::parse(&format!("{OK}population = 60\n")).unwrap();
        let c = &s.plan().unwrap()[0].config;
        assert_eq!(
            (c.population, c.target_species_min, c.target_species_max),
            (60, 4, 6)
        );
    }
}

#[cfg(test)]
mod files {
    use super::*;

    #[test]
    fn every_experiment_file_plans() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments");
        let mut seen = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                let spec = ExperimentSpec::parse(&std::fs::read_to_string(&p).unwrap())
                    .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                assert!(!spec.plan().unwrap().is_empty());
                seen += 1;
            }
        }
        assert!(seen >= 8, "smoke, ci, paper, four domains, dual_task_paper");
        let paper =
            ExperimentSpec::parse(&std::fs::read_to_string(format!("{dir}/paper.toml")).unwrap())
                .unwrap();
        let plan = paper.plan().unwrap();
        assert_eq!(plan.len(), 960);
        assert!(
            plan.iter()
                .all(|p| p.profile == ProfileKind::Original && p.generations == 2000)
        );
        assert_eq!(
            plan.iter().filter(|p| p.config.population == 500).count(),
            480
        );
    }
}
