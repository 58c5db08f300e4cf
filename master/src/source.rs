//! Where the reading commands (`report`, `export`, `replay`) find stored experiments: a database file, or a serving master.
//!
//! A database file is read directly (it may be in use by a master: SQLite's
//! WAL lets a reader in beside the writer); a master is asked through its
//! Control API. Both give the same [`ExperimentData`], so what is analysed
//! does not depend on where it was read.

use std::path::PathBuf;

use common::genome::{Genome, GenomeLimits};
use common::{Domain, Method, ProfileKind};
use proto::transport::Target;

use crate::client::{self, ClientError};
use crate::report::data::{ExperimentData, LoadError};
use crate::store::{Store, StoreError};

/// A source of stored experiments.
#[derive(Debug, Clone)]
pub enum Source {
    /// A database file, read directly.
    Database(PathBuf),
    /// A serving master.
    Master(Box<Target>),
}

/// Why stored data could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The database.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The experiment's history.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The master.
    #[error(transparent)]
    Client(#[from] ClientError),
    /// The stored genome does not parse.
    #[error("stored genome of run {run}: {detail}")]
    Genome {
        /// The run.
        run: u64,
        /// What is wrong.
        detail: String,
    },
    /// The run has no such generation.
    #[error("run {run} has no {}", match generation { 0 => "completed generation yet".to_string(), g => format!("generation {g}") })]
    NoGeneration {
        /// The run.
        run: u64,
        /// The generation asked for (0: the latest).
        generation: u32,
    },
    /// A database read on a blocking thread was lost.
    #[error("reading the database: {0}")]
    Join(String),
}

/// A stored champion with what is needed to evaluate it again.
#[derive(Debug, Clone)]
pub struct Champion {
    /// The genome.
    pub genome: Genome,
    /// Its run's domain.
    pub domain: Domain,
    /// Its run's method.
    pub method: Method,
    /// Its run's profile.
    pub profile: ProfileKind,
    /// Its generation.
    pub generation: u32,
}

impl Source {
    /// An experiment and all its runs' histories.
    pub async fn experiment(&self, id: u64) -> Result<ExperimentData, SourceError> {
        match self {
            Source::Database(db) => {
                let db = db.clone();
                blocking(move || {
                    let store = Store::open_existing(&db)?;
                    Ok(ExperimentData::from_store(&store, id)?)
                })
                .await
            }
            Source::Master(target) => {
                let mut c = client::connect(target).await?;
                Ok(ExperimentData::from_master(&mut c, id).await?)
            }
        }
    }

    /// A run's champion of `generation` (0: the latest).
    pub async fn champion(&self, run: u64, generation: u32) -> Result<Champion, SourceError> {
        let missing = SourceError::NoGeneration { run, generation };
        let (json, domain, method, profile, generation) = match self {
            Source::Database(db) => {
                let db = db.clone();
                blocking(move || {
                    let store = Store::open_existing(&db)?;
                    let row = store.run(run)?;
                    let (g, json, _) = store.champion(run, generation)?.ok_or(missing)?;
                    Ok((json, row.plan.domain, row.plan.method, row.plan.profile, g))
                })
                .await?
            }
            Source::Master(target) => {
                let mut c = client::connect(target).await?;
                let status = client::run_status(&mut c, run).await?;
                let spec = status
                    .spec
                    .ok_or_else(|| ClientError::Wire("a run without its spec".into()))?;
                let wire = |e: proto::BadEnum| ClientError::Wire(e.to_string());
                let champion = c
                    .get_champion(proto::v1::GetChampionRequest {
                        run_id: run,
                        generation,
                    })
                    .await
                    .map_err(ClientError::from)?
                    .into_inner();
                (
                    champion.genome_json,
                    proto::domain_from_wire(spec.domain, "domain").map_err(wire)?,
                    proto::method_from_wire(spec.method, "method").map_err(wire)?,
                    proto::profile_from_wire(spec.profile, "profile").map_err(wire)?,
                    champion.generation,
                )
            }
        };
        let genome = Genome::from_json(&json, &GenomeLimits::default()).map_err(|e| {
            SourceError::Genome {
                run,
                detail: e.to_string(),
            }
        })?;
        Ok(Champion {
            genome,
            domain,
            method,
            profile,
            generation,
        })
    }
}

/// Runs a database read on a blocking thread.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, SourceError> + Send + 'static,
) -> Result<T, SourceError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| SourceError::Join(e.to_string()))?
}
