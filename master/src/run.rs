//! One run's state machine: evaluate a generation, reproduce, checkpoint.
//!
//! A [`Run`] owns its population and its generator. The caller evaluates
//! [`Run::pending`] (in any order, on any workers) and hands the results
//! back in pending order to [`Run::next_generation`], which completes the
//! generation (statistics, ages, the log record) and reproduces the next
//! one. Elites keep their cached evaluation (same genome, same bits), so
//! only offspring are pending. [`Run::checkpoint`] is the complete state
//! between generations; [`Run::restore`] continues it identically.
//!
//! Evolution is a pure function of the seed and the results, so a run is
//! also recovered from an older checkpoint (a *snapshot*) plus the results
//! of every step since ([`encode_results`], [`Run::replay`]): the master
//! stores the small results per generation and the large snapshot rarely.

use common::evaluate::MIN_FITNESS;
use common::genome::Genome;
use common::rng::{RngState, RunRng, run_seed};
use common::{Domain, Method};
use serde::{Deserialize, Serialize};

use crate::neat::config::{ConfigError, NeatConfig};
use crate::neat::population::{EvalResult, Individual, Population, ReproductionError};

/// Version of the checkpoint format: 2 stores genomes in their protobuf
/// wire form after a JSON header (see [`Run::checkpoint_bytes`]); version 1,
/// all JSON, is still read.
pub const CHECKPOINT_VERSION: u32 = 2;

/// The first bytes of a version-2 checkpoint (a version-1 one starts with `{`).
pub const CHECKPOINT_MAGIC: &[u8; 6] = b"MBHCK\x02";

/// What can go wrong with a run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The wrong number of results.
    #[error("expected {expected} evaluation results for generation {generation}, got {got}")]
    ResultCount {
        expected: usize,
        got: usize,
        generation: u32,
    },
    /// A fitness that evaluation can never produce.
    #[error(
        "evaluation result {index} of generation {generation} has fitness {fitness}, not a finite number >= 1e-7"
    )]
    BadFitness {
        index: usize,
        fitness: f64,
        generation: u32,
    },
    /// An operator produced an invalid genome (a bug).
    #[error(transparent)]
    Reproduction(#[from] ReproductionError),
    /// A checkpoint of another format version.
    #[error(
        "checkpoint format version {found} is not supported (this build reads versions 1 to {expected})"
    )]
    CheckpointVersion { found: u32, expected: u32 },
    /// The checkpoint does not parse.
    #[error("checkpoint: {0}")]
    CheckpointData(String),
    /// A logged result set that does not parse.
    #[error("stored results of step {step}: {detail}")]
    ResultsData { step: u32, detail: String },
    /// The results log does not continue the snapshot.
    #[error("the results log jumps from step {expected} to step {found}: a step is missing")]
    ResultsGap { expected: u32, found: u32 },
}

/// The first bytes of a logged result set (see [`encode_results`]).
pub const RESULTS_MAGIC: &[u8; 6] = b"MBHRS\x01";

/// One step's results as stored in the master's log: [`RESULTS_MAGIC`],
/// then the results in pending order in postcard's compact form (each
/// fitness as its 8 IEEE bytes, so every bit survives).
pub fn encode_results(results: &[EvalResult]) -> Vec<u8> {
    let out = RESULTS_MAGIC.to_vec();
    postcard::to_extend(results, out).expect("a Vec grows as needed")
}

/// Reads a result set written by [`encode_results`] for step `step`.
pub fn decode_results(step: u32, bytes: &[u8]) -> Result<Vec<EvalResult>, RunError> {
    let data = |detail: String| RunError::ResultsData { step, detail };
    let body = bytes
        .strip_prefix(RESULTS_MAGIC)
        .ok_or_else(|| data("not a result set (wrong magic bytes)".into()))?;
    postcard::from_bytes(body).map_err(|e| data(e.to_string()))
}

/// A run's life-cycle state: stored, sent on the wire and shown in reports
/// by the names of [`RunState::as_str`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunState {
    /// Created, not started.
    Pending,
    /// Being evaluated.
    Running,
    /// Stopped by repeated failures; ResumeRun continues it.
    Paused,
    /// All generations done (or the stop fitness reached).
    Done,
    /// Cancelled by a user.
    Cancelled,
}

impl RunState {
    /// Every state, in life-cycle order.
    pub const ALL: [RunState; 5] = [
        RunState::Pending,
        RunState::Running,
        RunState::Paused,
        RunState::Done,
        RunState::Cancelled,
    ];

    /// The name stored, shown and serialised.
    pub fn as_str(self) -> &'static str {
        match self {
            RunState::Pending => "pending",
            RunState::Running => "running",
            RunState::Paused => "paused",
            RunState::Done => "done",
            RunState::Cancelled => "cancelled",
        }
    }

    /// Whether the run will not change any more without a user.
    pub fn is_final(self) -> bool {
        matches!(self, RunState::Done | RunState::Cancelled)
    }
}

impl std::fmt::Display for RunState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is not a run state.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{0}' is not a run state (pending, running, paused, done, cancelled)")]
pub struct UnknownRunState(pub String);

impl std::str::FromStr for RunState {
    type Err = UnknownRunState;
    fn from_str(s: &str) -> Result<RunState, UnknownRunState> {
        RunState::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| UnknownRunState(s.to_string()))
    }
}

/// One species' size after a generation's statistics pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SpeciesSize {
    /// The species' id (unique within its run, never reused).
    pub id: u64,
    /// Its members.
    pub size: u32,
}

/// One generation's statistics: the row the store keeps, the summary the
/// wire sends, the point the report plots. One type for all of them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerationStats {
    /// Generation number, from 1.
    pub generation: u32,
    /// This generation's champion fitness.
    pub champion_fitness: f64,
    /// The best champion fitness so far (running maximum from 0).
    pub best_fitness: f64,
    /// Mean fitness of the population.
    pub mean_fitness: f64,
    /// Species after the statistics pass.
    pub species: u32,
    /// The champion's whole modules, floor(O / K).
    pub champion_modules: u32,
    /// Brains the champion used in at least one step.
    pub champion_brains_used: u32,
    /// Evaluations done for this generation (elites' cached results excluded).
    pub evaluations: u64,
    /// The champion CPPN's neurons (bias, inputs, outputs and hidden).
    pub champion_neurons: u32,
    /// The champion CPPN's links.
    pub champion_links: u32,
    /// Every species' size, in ascending id; they sum to the population.
    /// Empty for generations stored before schema version 3 recorded them.
    pub species_sizes: Vec<SpeciesSize>,
}

/// What one generation produced: its statistics, plus the champion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerationRecord {
    /// The statistics.
    pub stats: GenerationStats,
    /// The champion's genome id.
    pub champion_id: u64,
    /// The champion genome.
    pub champion: Genome,
    /// The champion's evaluation result.
    pub champion_result: EvalResult,
}

/// The complete state between generations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Format version.
    pub version: u32,
    /// Domain.
    pub domain: Domain,
    /// Method.
    pub method: Method,
    /// Parameters.
    pub config: NeatConfig,
    /// Generations completed.
    pub generation: u32,
    /// Whether generation 0 has been evaluated and speciated.
    pub initialised: bool,
    /// The running best champion fitness.
    pub best_fitness: f64,
    /// The generator.
    pub rng: RngState,
    /// Population, species, threshold, counters.
    pub population: Population,
}

/// One evolutionary run.
#[derive(Debug, Clone)]
pub struct Run {
    domain: Domain,
    method: Method,
    config: NeatConfig,
    rng: RunRng,
    population: Population,
    generation: u32,
    initialised: bool,
    best_fitness: f64,
    /// The pending offspring that differ from a parent in link weights
    /// only, as (child id, parent id): what the last reproduction reported
    /// ([`Population::reproduce`]). Not part of the state: a restored run
    /// starts without it, and only the wire encoding looks at it.
    reweighted: Vec<(u64, u64)>,
}

impl Run {
    /// A new run whose generator is seeded with `seed` (see [`Run::seed_for`]).
    pub fn new(
        domain: Domain,
        method: Method,
        config: NeatConfig,
        seed: u64,
    ) -> Result<Run, RunError> {
        config.validate()?;
        let mut rng = RunRng::new(seed);
        let population = Population::initial(&mut rng, &config, domain, method);
        Ok(Run {
            domain,
            method,
            config,
            rng,
            population,
            generation: 0,
            initialised: false,
            best_fitness: 0.0,
            reweighted: Vec::new(),
        })
    }

    /// The generator seed of replicate `replicate` of an experiment.
    pub fn seed_for(experiment_seed: u64, domain: Domain, method: Method, replicate: u32) -> u64 {
        run_seed(experiment_seed, domain.as_str(), method.as_str(), replicate)
    }

    /// The genomes awaiting evaluation, in population-list order.
    pub fn pending(&self) -> Vec<(u64, &Genome)> {
        self.population
            .individuals
            .iter()
            .filter(|x| x.result.is_none())
            .map(|x| (x.id, &x.genome))
            .collect()
    }

    /// Completes the current generation with the results of [`Run::pending`]
    /// (same order) and reproduces the next. Returns the generation's record
    /// (None for generation 0, which is not logged).
    pub fn next_generation(
        &mut self,
        results: Vec<EvalResult>,
    ) -> Result<Option<GenerationRecord>, RunError> {
        let pending: Vec<usize> = (0..self.population.individuals.len())
            .filter(|&i| self.population.individuals[i].result.is_none())
            .collect();
        if results.len() != pending.len() {
            return Err(RunError::ResultCount {
                expected: pending.len(),
                got: results.len(),
                generation: self.generation + u32::from(self.initialised),
            });
        }
        for (index, r) in results.iter().enumerate() {
            if !(r.fitness.is_finite() && r.fitness >= MIN_FITNESS) {
                return Err(RunError::BadFitness {
                    index,
                    fitness: r.fitness,
                    generation: self.generation + u32::from(self.initialised),
                });
            }
        }
        let evaluations = results.len();
        for (i, r) in pending.into_iter().zip(results) {
            self.population.individuals[i].result = Some(r);
        }
        let record = if self.initialised {
            self.population.statistics(&mut self.rng, &self.config);
            self.population.age();
            self.generation += 1;
            let champion = self.population.champion();
            self.best_fitness = self.best_fitness.max(champion.fitness());
            let result = champion.result.clone().expect("evaluated");
            Some(GenerationRecord {
                stats: GenerationStats {
                    generation: self.generation,
                    champion_fitness: champion.fitness(),
                    best_fitness: self.best_fitness,
                    mean_fitness: self.population.mean_fitness(),
                    species: self.population.species.len() as u32,
                    champion_modules: champion.genome.modules() as u32,
                    champion_brains_used: result.brains_used() as u32,
                    evaluations: evaluations as u64,
                    champion_neurons: champion.genome.neurons().len() as u32,
                    champion_links: champion.genome.links().len() as u32,
                    species_sizes: self
                        .population
                        .species
                        .iter()
                        .map(|s| SpeciesSize {
                            id: s.id,
                            size: s.members.len() as u32,
                        })
                        .collect(),
                },
                champion_id: champion.id,
                champion: champion.genome.clone(),
                champion_result: result,
            })
        } else {
            self.population.initialise(&mut self.rng, &self.config);
            self.initialised = true;
            None
        };
        self.reweighted = self
            .population
            .reproduce(&mut self.rng, &self.config, self.method)?;
        Ok(record)
    }

    /// The pending genomes that are a parent's with other link weights
    /// (only): weight mutants and most crossover children. As (child id,
    /// parent id), parents of the generation before, in birth order (so by
    /// ascending child id); empty after a restore.
    /// The master patches such a child's wire bytes from its parent's
    /// (`crate::genomes`).
    pub fn reweighted(&self) -> &[(u64, u64)] {
        &self.reweighted
    }

    /// Generations completed.
    pub fn generation(&self) -> u32 {
        self.generation
    }

    /// Result sets applied so far: generation 0 (the initial population) is
    /// step 0, so this is one more than [`Run::generation`] once initialised.
    pub fn step(&self) -> u32 {
        self.generation + u32::from(self.initialised)
    }

    /// Applies logged result sets `(step, bytes)` in order, as
    /// [`Run::next_generation`] applied them when they arrived: the run ends
    /// in the same state, bit for bit. Sets of steps already applied are
    /// skipped; a missing step is an error.
    pub fn replay<'a>(
        &mut self,
        log: impl IntoIterator<Item = (u32, &'a [u8])>,
    ) -> Result<(), RunError> {
        for (step, bytes) in log {
            if step < self.step() {
                continue;
            }
            if step > self.step() {
                return Err(RunError::ResultsGap {
                    expected: self.step(),
                    found: step,
                });
            }
            self.next_generation(decode_results(step, bytes)?)?;
        }
        Ok(())
    }

    /// The domain.
    pub fn domain(&self) -> Domain {
        self.domain
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The parameters.
    pub fn config(&self) -> &NeatConfig {
        &self.config
    }

    /// The population (read only).
    pub fn population(&self) -> &Population {
        &self.population
    }

    /// The complete state.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            version: CHECKPOINT_VERSION,
            domain: self.domain,
            method: self.method,
            config: self.config.clone(),
            generation: self.generation,
            initialised: self.initialised,
            best_fitness: self.best_fitness,
            rng: self.rng.state(),
            population: self.population.clone(),
        }
    }

    /// The checkpoint as bytes, format version 2: [`CHECKPOINT_MAGIC`], the
    /// length (u32, little-endian) of a JSON header holding everything but
    /// the genomes, the header, then each individual's genome in order as a
    /// length-delimited protobuf `Genome` (the wire form, which keeps every
    /// bit). About a quarter of the all-JSON size and far cheaper to write:
    /// the master stores one per run snapshot (`docs/performance.md`).
    pub fn checkpoint_bytes(&self) -> Vec<u8> {
        self.checkpoint_bytes_with(|_| None)
    }

    /// [`Run::checkpoint_bytes`], taking each genome's encoding from
    /// `encoded` (by genome id) where it has it, which must be
    /// [`proto::encoded::encode_core_genome`]'s bytes for that genome (the
    /// wire genomes the leases carry are: `crate::genomes`), so that a
    /// genome sent to the workers is not encoded again for a snapshot.
    pub fn checkpoint_bytes_with<'a>(&self, encoded: impl Fn(u64) -> Option<&'a [u8]>) -> Vec<u8> {
        let header = serde_json::to_vec(&CheckpointHeader::of(self))
            .expect("a checkpoint header always serialises");
        let mut out = Vec::with_capacity(header.len() + 1024 * self.population.individuals.len());
        out.extend_from_slice(CHECKPOINT_MAGIC);
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&header);
        for i in &self.population.individuals {
            // A length-delimited Genome message, written straight from the
            // genome unless its bytes are at hand.
            let made;
            let genome = match encoded(i.id) {
                Some(bytes) => bytes,
                None => {
                    made = proto::encoded::encode_core_genome(&i.genome);
                    &made[..]
                }
            };
            prost::encoding::encode_varint(genome.len() as u64, &mut out);
            out.extend_from_slice(genome);
        }
        out
    }

    /// The checkpoint in the all-JSON format version 1 (for tests and tools).
    pub fn checkpoint_json(&self) -> Vec<u8> {
        let mut c = self.checkpoint();
        c.version = 1;
        serde_json::to_vec(&c).expect("a checkpoint always serialises")
    }

    /// Continues from a checkpoint.
    pub fn restore(c: Checkpoint) -> Result<Run, RunError> {
        if !(1..=CHECKPOINT_VERSION).contains(&c.version) {
            return Err(RunError::CheckpointVersion {
                found: c.version,
                expected: CHECKPOINT_VERSION,
            });
        }
        c.config.validate()?;
        Ok(Run {
            domain: c.domain,
            method: c.method,
            config: c.config,
            rng: RunRng::from_state(c.rng),
            population: c.population,
            generation: c.generation,
            initialised: c.initialised,
            best_fitness: c.best_fitness,
            reweighted: Vec::new(),
        })
    }

    /// Continues from checkpoint bytes of either format version.
    pub fn restore_bytes(bytes: &[u8]) -> Result<Run, RunError> {
        let data = |e: String| RunError::CheckpointData(e);
        let Some(rest) = bytes.strip_prefix(CHECKPOINT_MAGIC) else {
            let c: Checkpoint = serde_json::from_slice(bytes).map_err(|e| data(e.to_string()))?;
            return Run::restore(c);
        };
        let (len, rest) = rest
            .split_first_chunk::<4>()
            .ok_or_else(|| data("truncated before the header length".into()))?;
        let len = u32::from_le_bytes(*len) as usize;
        if rest.len() < len {
            return Err(data(format!(
                "the header needs {len} bytes, {} remain",
                rest.len()
            )));
        }
        let (header, mut genomes) = rest.split_at(len);
        let header: CheckpointHeader =
            serde_json::from_slice(header).map_err(|e| data(format!("header: {e}")))?;
        let limits = common::genome::GenomeLimits::default();
        let mut decoded = Vec::with_capacity(header.population.individuals.len());
        for k in 0..header.population.individuals.len() {
            use prost::Message;
            let w = proto::v1::Genome::decode_length_delimited(&mut genomes)
                .map_err(|e| data(format!("genome {k}: {e}")))?;
            let g = proto::genome_from_wire(&w, header.method, &limits)
                .map_err(|e| data(format!("genome {k}: {e}")))?;
            decoded.push(g);
        }
        if !genomes.is_empty() {
            return Err(data(format!(
                "{} bytes after the last genome",
                genomes.len()
            )));
        }
        Run::restore(header.into_checkpoint(decoded))
    }
}

/// A version-2 checkpoint's JSON header: the [`Checkpoint`] without the genomes.
#[derive(Serialize, Deserialize)]
struct CheckpointHeader {
    version: u32,
    domain: Domain,
    method: Method,
    config: NeatConfig,
    generation: u32,
    initialised: bool,
    best_fitness: f64,
    rng: RngState,
    population: PopulationHeader,
}

/// [`Population`] without the genomes.
#[derive(Serialize, Deserialize)]
struct PopulationHeader {
    individuals: Vec<IndividualHeader>,
    species: Vec<crate::neat::speciate::Species>,
    threshold: f64,
    delta: f64,
    adjusting: bool,
    complexity: f32,
    complexity_ref: f32,
    innovations: crate::neat::mutate::Innovations,
    next_genome: u64,
    next_species: u64,
}

/// [`Individual`] without its genome.
#[derive(Serialize, Deserialize)]
struct IndividualHeader {
    id: u64,
    age: u32,
    species: u64,
    parent_species: [Option<u64>; 2],
    result: Option<EvalResult>,
}

impl CheckpointHeader {
    fn of(run: &Run) -> CheckpointHeader {
        // Destructured field by field, so a field added to the population
        // or an individual cannot be left out of checkpoints unnoticed.
        let Population {
            individuals,
            species,
            threshold,
            delta,
            adjusting,
            complexity,
            complexity_ref,
            innovations,
            next_genome,
            next_species,
        } = &run.population;
        CheckpointHeader {
            version: CHECKPOINT_VERSION,
            domain: run.domain,
            method: run.method,
            config: run.config.clone(),
            generation: run.generation,
            initialised: run.initialised,
            best_fitness: run.best_fitness,
            rng: run.rng.state(),
            population: PopulationHeader {
                individuals: individuals
                    .iter()
                    .map(|i| {
                        let Individual {
                            id,
                            genome: _,
                            age,
                            species,
                            parent_species,
                            result,
                        } = i;
                        IndividualHeader {
                            id: *id,
                            age: *age,
                            species: *species,
                            parent_species: *parent_species,
                            result: result.clone(),
                        }
                    })
                    .collect(),
                species: species.clone(),
                threshold: *threshold,
                delta: *delta,
                adjusting: *adjusting,
                complexity: *complexity,
                complexity_ref: *complexity_ref,
                innovations: innovations.clone(),
                next_genome: *next_genome,
                next_species: *next_species,
            },
        }
    }

    fn into_checkpoint(self, genomes: Vec<Genome>) -> Checkpoint {
        let p = self.population;
        Checkpoint {
            version: self.version,
            domain: self.domain,
            method: self.method,
            config: self.config,
            generation: self.generation,
            initialised: self.initialised,
            best_fitness: self.best_fitness,
            rng: self.rng,
            population: Population {
                individuals: p
                    .individuals
                    .into_iter()
                    .zip(genomes)
                    .map(|(i, genome)| Individual {
                        id: i.id,
                        genome,
                        age: i.age,
                        species: i.species,
                        parent_species: i.parent_species,
                        result: i.result,
                    })
                    .collect(),
                species: p.species,
                threshold: p.threshold,
                delta: p.delta,
                adjusting: p.adjusting,
                complexity: p.complexity,
                complexity_ref: p.complexity_ref,
                innovations: p.innovations,
                next_genome: p.next_genome,
                next_species: p.next_species,
            },
        }
    }
}
