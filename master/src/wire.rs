//! The master's own types on the wire: run states, generation statistics, run plans, run statuses, experiment rows and workers.
//!
//! The `proto` crate converts the evaluation core's types; this module
//! converts the master's. No other module of the master builds or reads
//! these messages field by field, so the store, the services, the client
//! and the report cannot disagree about what a field means.

use proto::{BadEnum, v1};

use crate::experiment::RunPlan;
use crate::run::{GenerationStats, RunState, SpeciesSize};
use crate::scheduler::WorkerEntry;
use crate::store::RunRow;

impl From<RunState> for v1::RunState {
    fn from(s: RunState) -> v1::RunState {
        match s {
            RunState::Pending => v1::RunState::Pending,
            RunState::Running => v1::RunState::Running,
            RunState::Paused => v1::RunState::Paused,
            RunState::Done => v1::RunState::Done,
            RunState::Cancelled => v1::RunState::Cancelled,
        }
    }
}

/// Reads a wire run state.
pub fn run_state_from_wire(value: i32, field: &'static str) -> Result<RunState, BadEnum> {
    match v1::RunState::try_from(value) {
        Ok(v1::RunState::Pending) => Ok(RunState::Pending),
        Ok(v1::RunState::Running) => Ok(RunState::Running),
        Ok(v1::RunState::Paused) => Ok(RunState::Paused),
        Ok(v1::RunState::Done) => Ok(RunState::Done),
        Ok(v1::RunState::Cancelled) => Ok(RunState::Cancelled),
        _ => Err(BadEnum {
            field,
            value,
            what: "run state",
        }),
    }
}

/// A run's generation statistics and its state after that generation, as WatchRun sends them.
pub fn summary_to_wire(run_id: u64, g: &GenerationStats, state: RunState) -> v1::GenerationSummary {
    v1::GenerationSummary {
        run_id,
        generation: g.generation,
        champion_fitness: g.champion_fitness,
        best_fitness: g.best_fitness,
        mean_fitness: g.mean_fitness,
        species: g.species,
        champion_modules: g.champion_modules,
        champion_brains_used: g.champion_brains_used,
        evaluations: g.evaluations,
        state: v1::RunState::from(state) as i32,
        champion_neurons: g.champion_neurons,
        champion_links: g.champion_links,
        species_sizes: g
            .species_sizes
            .iter()
            .map(|s| v1::SpeciesSize {
                id: s.id,
                size: s.size,
            })
            .collect(),
    }
}

/// The statistics of a wire generation summary.
pub fn stats_from_wire(g: &v1::GenerationSummary) -> GenerationStats {
    GenerationStats {
        generation: g.generation,
        champion_fitness: g.champion_fitness,
        best_fitness: g.best_fitness,
        mean_fitness: g.mean_fitness,
        species: g.species,
        champion_modules: g.champion_modules,
        champion_brains_used: g.champion_brains_used,
        evaluations: g.evaluations,
        champion_neurons: g.champion_neurons,
        champion_links: g.champion_links,
        species_sizes: g
            .species_sizes
            .iter()
            .map(|s| SpeciesSize {
                id: s.id,
                size: s.size,
            })
            .collect(),
    }
}

/// The wire form of a run plan (run id 0 for a plan not yet created).
pub fn run_spec_to_wire(run_id: u64, p: &RunPlan) -> v1::RunSpec {
    v1::RunSpec {
        run_id,
        domain: v1::Domain::from(p.domain) as i32,
        method: v1::Method::from(p.method) as i32,
        replicate: p.replicate,
        seed: p.seed,
        population: p.config.population as u32,
        generations: p.generations,
        profile: v1::Profile::from(p.profile) as i32,
    }
}

/// The wire form of an experiment row.
pub fn experiment_to_wire(e: crate::store::ExperimentRow) -> v1::Experiment {
    v1::Experiment {
        experiment_id: e.id,
        name: e.name,
        seed: e.seed,
        runs_total: e.runs_total,
        runs_done: e.runs_done,
        created_unix_ms: e.created_ms,
        cancelled: e.cancelled,
        toml: e.toml,
    }
}

/// What GetRun reports of a run beyond its stored row: the scheduler's live view.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLive {
    /// Workers holding leases of the run.
    pub workers_busy: u32,
    /// Estimated seconds to completion; negative when unknown.
    pub eta_seconds: f64,
    /// Why the run is paused (empty when it is not).
    pub pause_reason: String,
    /// Quarantined workers' results in its applied generations.
    pub suspects: Vec<crate::store::Suspect>,
}

/// A run's status: its stored row (with its latest generation's
/// statistics) and its live view.
pub fn run_status_to_wire(row: &RunRow, live: RunLive) -> v1::RunStatus {
    let last = row.last.as_ref();
    v1::RunStatus {
        spec: Some(run_spec_to_wire(row.id, &row.plan)),
        experiment_id: row.experiment_id,
        state: v1::RunState::from(row.state) as i32,
        generation: row.generation,
        best_fitness: row.best_fitness,
        mean_fitness: last.map_or(0.0, |g| g.mean_fitness),
        species: last.map_or(0, |g| g.species),
        champion_modules: last.map_or(0, |g| g.champion_modules),
        champion_brains_used: last.map_or(0, |g| g.champion_brains_used),
        evaluations: row.evaluations,
        workers_busy: live.workers_busy,
        eta_seconds: live.eta_seconds,
        pause_reason: live.pause_reason,
        code_version: row.code_version.clone(),
        fingerprint: row.fingerprint.clone(),
        suspect: live
            .suspects
            .into_iter()
            .map(|s| v1::SuspectResults {
                worker: s.worker,
                reason: s.reason,
                generations: s.generations,
                evaluations: s.evaluations,
                released_unix_ms: s.released_ms.unwrap_or(0),
            })
            .collect(),
    }
}

/// A connected worker as ListWorkers shows it.
pub fn worker_to_wire(w: &WorkerEntry, live_leases: usize) -> v1::WorkerInfo {
    v1::WorkerInfo {
        worker_id: w.id.to_string(),
        name: w.name.clone(),
        slots: w.slots as u32,
        live_leases: live_leases as u32,
        evaluations: w.evaluations,
        connected_unix_ms: w.connected_ms,
        code_version: w.code_version.clone(),
        evaluations_per_second: w.rate.map_or(0.0, |r| r * w.slots as f64),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_run_state_survives_the_wire() {
        for s in RunState::ALL {
            let w = v1::RunState::from(s) as i32;
            assert_eq!(run_state_from_wire(w, "state"), Ok(s));
            assert_eq!(s.as_str().parse::<RunState>(), Ok(s));
        }
        assert!(run_state_from_wire(0, "state").is_err());
        assert!(run_state_from_wire(99, "state").is_err());
        assert!("finished".parse::<RunState>().is_err());
    }

    #[test]
    fn generation_stats_survive_the_wire() {
        let g = GenerationStats {
            generation: 7,
            champion_fitness: 0.75,
            best_fitness: 0.875,
            mean_fitness: 0.25,
            species: 9,
            champion_modules: 3,
            champion_brains_used: 2,
            evaluations: 290,
            champion_neurons: 14,
            champion_links: 31,
            species_sizes: vec![
                SpeciesSize { id: 3, size: 200 },
                SpeciesSize { id: 11, size: 100 },
            ],
        };
        let w = summary_to_wire(4, &g, RunState::Paused);
        assert_eq!((w.run_id, w.state), (4, v1::RunState::Paused as i32));
        assert_eq!(stats_from_wire(&w), g);
    }
}
