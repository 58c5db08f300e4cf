//! `worker eval`: evaluate one genome file and describe the outcome as JSON.

use std::path::Path;

use common::evaluate::{EvalError, Evaluation, evaluate};
use common::genome::{Genome, GenomeError, GenomeLimits};
use common::{Domain, Method, ProfileKind};

/// Why a genome file could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum EvalFileError {
    /// The file could not be read.
    #[error("cannot read genome file {path}: {reason}")]
    Read {
        path: String,
        reason: std::io::Error,
    },
    /// The file is not a valid genome.
    #[error("{path}: {reason}")]
    Genome { path: String, reason: GenomeError },
    /// The genome does not fit the domain and method.
    #[error("{path}: {reason}")]
    Eval { path: String, reason: EvalError },
}

/// Reads, validates and evaluates a genome file.
pub fn eval_file(
    path: &Path,
    domain: Domain,
    method: Method,
    profile: ProfileKind,
    trajectory: bool,
) -> Result<Evaluation, EvalFileError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|reason| EvalFileError::Read {
        path: shown.clone(),
        reason,
    })?;
    let genome = Genome::from_json(&text, &GenomeLimits::default()).map_err(|reason| {
        EvalFileError::Genome {
            path: shown.clone(),
            reason,
        }
    })?;
    evaluate(&genome, domain, method, profile, trajectory).map_err(|reason| EvalFileError::Eval {
        path: shown,
        reason,
    })
}
