//! An experiment's stored history, loaded for analysis from a database file
//! or from a serving master: one type for both, so the report, the export
//! and the replay cannot disagree about what was stored.

use common::{Domain, Method, ProfileKind};
use proto::v1;
use serde::Serialize;

use crate::client::{self, ClientError};
use crate::experiment::ExperimentSpec;
use crate::run::{GenerationStats, RunState};
use crate::store::{Store, StoreError};
use crate::wire::{run_state_from_wire, stats_from_wire};

/// Why an experiment's history cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The database failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// No such experiment.
    #[error("no experiment {0} (`master status` lists the runs and their experiments)")]
    NoExperiment(u64),
    /// The stored experiment TOML no longer parses.
    #[error("experiment {id}: stored TOML: {detail}")]
    Spec {
        /// Experiment.
        id: u64,
        /// What is wrong.
        detail: String,
    },
    /// A master call failed (in the message, so not also a `source`).
    #[error("master: {0}")]
    Rpc(ClientError),
    /// A master answer did not make sense.
    #[error("master sent {0}")]
    Wire(String),
}

/// The last stored champion of a run: what the brains-used analysis needs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FinalChampion {
    /// Its generation.
    pub generation: u32,
    /// Its genome JSON.
    pub genome_json: String,
    /// Per robot, steps per brain.
    pub brain_steps: Vec<Vec<u64>>,
}

/// One run and its history.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunData {
    /// Run id.
    pub id: u64,
    /// Domain.
    pub domain: Domain,
    /// Method.
    pub method: Method,
    /// Replicate, from 0.
    pub replicate: u32,
    /// Its state.
    pub state: RunState,
    /// The generation limit.
    pub generations: u32,
    /// Every stored generation, in order.
    pub history: Vec<GenerationStats>,
    /// The latest champion, if any generation is stored.
    pub champion: Option<FinalChampion>,
}

impl RunData {
    /// A stored run row with its history and latest champion.
    pub fn of_row(
        r: &crate::store::RunRow,
        history: Vec<GenerationStats>,
        champion: Option<FinalChampion>,
    ) -> RunData {
        RunData {
            id: r.id,
            domain: r.plan.domain,
            method: r.plan.method,
            replicate: r.plan.replicate,
            state: r.state,
            generations: r.plan.generations,
            history,
            champion,
        }
    }
}

/// An experiment and all its runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExperimentData {
    /// Experiment id.
    pub id: u64,
    /// Name.
    pub name: String,
    /// Seed.
    pub seed: u64,
    /// Evaluation profile.
    pub profile: ProfileKind,
    /// Early stop fitness.
    pub stop_at_fitness: Option<f64>,
    /// The submitted TOML.
    pub toml: String,
    /// Runs in id order.
    pub runs: Vec<RunData>,
}

impl ExperimentData {
    /// An experiment from its stored row's fields, its parsed spec and its runs.
    fn new(
        id: u64,
        name: String,
        seed: u64,
        toml: String,
        spec: &ExperimentSpec,
        runs: Vec<RunData>,
    ) -> ExperimentData {
        ExperimentData {
            id,
            name,
            seed,
            profile: spec.profile,
            stop_at_fitness: spec.stop_at_fitness,
            toml,
            runs,
        }
    }

    /// Loads an experiment from an open store.
    pub fn from_store(store: &Store, id: u64) -> Result<ExperimentData, LoadError> {
        let exp = store
            .experiments()?
            .into_iter()
            .find(|e| e.id == id)
            .ok_or(LoadError::NoExperiment(id))?;
        let spec = parse_spec(id, &exp.toml)?;
        let mut runs = Vec::new();
        for r in store.runs(Some(id))? {
            let history = store.generations(r.id, 1)?;
            let champion =
                store
                    .champion(r.id, 0)?
                    .map(|(generation, genome_json, brain_steps)| FinalChampion {
                        generation,
                        genome_json,
                        brain_steps,
                    });
            runs.push(RunData::of_row(&r, history, champion));
        }
        Ok(ExperimentData::new(
            id, exp.name, exp.seed, exp.toml, &spec, runs,
        ))
    }

    /// Loads an experiment from a serving master through its Control API
    /// (ListExperiments, ListRuns, WatchRun of the stored generations,
    /// GetChampion). Runs still going are read up to their latest generation.
    pub async fn from_master(
        client: &mut client::ControlClient,
        id: u64,
    ) -> Result<ExperimentData, LoadError> {
        let rpc = |s: tonic::Status| LoadError::Rpc(ClientError::from(s));
        let exp = client
            .list_experiments(v1::ListExperimentsRequest {})
            .await
            .map_err(rpc)?
            .into_inner()
            .experiments
            .into_iter()
            .find(|e| e.experiment_id == id)
            .ok_or(LoadError::NoExperiment(id))?;
        let spec = parse_spec(id, &exp.toml)?;
        let statuses = client
            .list_runs(v1::ListRunsRequest {
                experiment_id: id,
                ..Default::default()
            })
            .await
            .map_err(rpc)?
            .into_inner()
            .runs;
        let mut runs = Vec::new();
        for st in statuses {
            let rs = st
                .spec
                .ok_or_else(|| LoadError::Wire("a run status without its spec".into()))?;
            let domain = proto::domain_from_wire(rs.domain, "domain")
                .map_err(|e| LoadError::Wire(e.to_string()))?;
            let method = proto::method_from_wire(rs.method, "method")
                .map_err(|e| LoadError::Wire(e.to_string()))?;
            let mut history = Vec::new();
            if st.generation > 0 {
                let mut stream = client::watch_run(client, rs.run_id, 1)
                    .await
                    .map_err(LoadError::Rpc)?;
                while let Some(g) = stream.message().await.map_err(rpc)? {
                    history.push(stats_from_wire(&g));
                    if g.generation >= st.generation {
                        break;
                    }
                }
            }
            let champion = match history.last() {
                None => None,
                Some(last) => {
                    let c = client
                        .get_champion(v1::GetChampionRequest {
                            run_id: rs.run_id,
                            generation: last.generation,
                        })
                        .await
                        .map_err(rpc)?
                        .into_inner();
                    let brain_steps = c
                        .evaluation
                        .map(|e| e.brain_steps.into_iter().map(|b| b.steps).collect())
                        .unwrap_or_default();
                    Some(FinalChampion {
                        generation: c.generation,
                        genome_json: c.genome_json,
                        brain_steps,
                    })
                }
            };
            runs.push(RunData {
                id: rs.run_id,
                domain,
                method,
                replicate: rs.replicate,
                state: run_state_from_wire(st.state, "state")
                    .map_err(|e| LoadError::Wire(e.to_string()))?,
                generations: rs.generations,
                history,
                champion,
            });
        }
        runs.sort_by_key(|r| r.id);
        Ok(ExperimentData::new(
            id, exp.name, exp.seed, exp.toml, &spec, runs,
        ))
    }

    /// The domains present, in the order of [`Domain::ALL`].
    pub fn domains(&self) -> Vec<Domain> {
        Domain::ALL
            .iter()
            .copied()
            .filter(|d| self.runs.iter().any(|r| r.domain == *d))
            .collect()
    }
}

fn parse_spec(id: u64, toml: &str) -> Result<ExperimentSpec, LoadError> {
    ExperimentSpec::parse(toml).map_err(|e| LoadError::Spec {
        id,
        detail: e.to_string(),
    })
}
