//! The Control service: experiments and runs for users (and grpcurl).
//!
//! Read-only calls are open; CreateExperiment, CancelRun, ResumeRun and
//! CancelExperiment need the bearer token when one is configured. Every
//! request field is validated (INVALID_ARGUMENT naming the field); unknown
//! ids are NOT_FOUND.

use std::pin::Pin;
use std::sync::Arc;

use common::genome::{Genome, GenomeLimits};
use proto::v1;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use super::Master;
use crate::experiment::ExperimentSpec;
use crate::run::RunState;
use crate::store::{RunRow, StoreError};
use crate::wire::{
    RunLive, experiment_to_wire, run_spec_to_wire, run_state_from_wire, run_status_to_wire,
    summary_to_wire, worker_to_wire,
};

/// Largest experiment TOML accepted.
pub const MAX_TOML_BYTES: usize = 1 << 20;

/// The Control service.
pub struct ControlService {
    master: Arc<Master>,
}

impl ControlService {
    /// The service over shared master state.
    pub fn new(master: Arc<Master>) -> ControlService {
        ControlService { master }
    }

    fn auth<T>(&self, req: &Request<T>) -> Result<(), Status> {
        super::auth::check(self.master.token.as_deref(), req)
    }
}

fn store_status(e: StoreError) -> Status {
    match e {
        StoreError::NotFound { .. } => Status::not_found(e.to_string()),
        other => Status::internal(other.to_string()),
    }
}

fn need_id(id: u64, field: &str) -> Result<u64, Status> {
    if id == 0 {
        Err(Status::invalid_argument(format!(
            "{field} must be set (ids start at 1)"
        )))
    } else {
        Ok(id)
    }
}

impl ControlService {
    /// The wire status of a run; `quarantine` is [`Store::any_quarantine`]'s
    /// answer, asked once per listing rather than once per run.
    ///
    /// [`Store::any_quarantine`]: crate::store::Store::any_quarantine
    fn status(&self, row: &RunRow, quarantine: bool) -> Result<v1::RunStatus, Status> {
        let (workers_busy, paused) = {
            let s = self.master.sched.lock().expect("scheduler lock");
            (
                s.workers_busy(row.id),
                s.run(row.id).and_then(|r| r.paused.clone()),
            )
        };
        let eta = self
            .master
            .meta
            .lock()
            .expect("meta lock")
            .get(&row.id)
            .map_or(-1.0, |m| {
                let done = row.generation.saturating_sub(m.started.1);
                if done == 0 || row.state.is_final() {
                    -1.0
                } else {
                    m.started.0.elapsed().as_secs_f64() / done as f64
                        * (m.plan.generations - row.generation.min(m.plan.generations)) as f64
                }
            });
        let store = &self.master.store;
        // No quarantine ever (the usual case): no query per run.
        let suspects = if quarantine {
            store.suspects(row.id).map_err(store_status)?
        } else {
            Vec::new()
        };
        let live = RunLive {
            workers_busy: workers_busy as u32,
            eta_seconds: eta,
            pause_reason: paused.unwrap_or_else(|| row.pause_reason.clone()),
            suspects,
        };
        Ok(run_status_to_wire(row, live))
    }

    /// The wire status of run `id`.
    fn single_status(&self, id: u64) -> Result<v1::RunStatus, Status> {
        let quarantine = self.master.store.any_quarantine().map_err(store_status)?;
        self.status(&self.run_row(id)?, quarantine)
    }

    fn run_row(&self, id: u64) -> Result<RunRow, Status> {
        self.master.store.run(id).map_err(store_status)
    }

    fn cancel(&self, row: &RunRow) -> Result<(), Status> {
        self.master
            .store
            .set_state(row.id, RunState::Cancelled, "")
            .map_err(store_status)?;
        self.master
            .sched
            .lock()
            .expect("scheduler lock")
            .remove_run(row.id);
        self.master.meta.lock().expect("meta lock").remove(&row.id);
        Ok(())
    }
}

type SummaryStream =
    Pin<Box<dyn Stream<Item = Result<v1::GenerationSummary, Status>> + Send + 'static>>;

#[tonic::async_trait]
impl v1::control_server::Control for ControlService {
    async fn create_experiment(
        &self,
        req: Request<v1::CreateExperimentRequest>,
    ) -> Result<Response<v1::CreateExperimentResponse>, Status> {
        if !req.get_ref().dry_run {
            self.auth(&req)?;
        }
        let r = req.into_inner();
        if r.toml.len() > MAX_TOML_BYTES {
            return Err(Status::invalid_argument(format!(
                "toml is {} bytes, more than {MAX_TOML_BYTES}",
                r.toml.len()
            )));
        }
        let spec =
            ExperimentSpec::parse(&r.toml).map_err(|e| Status::invalid_argument(e.to_string()))?;
        let plans = spec
            .plan()
            .map_err(|e| Status::invalid_argument(e.to_string()))?;
        if r.dry_run {
            return Ok(Response::new(v1::CreateExperimentResponse {
                experiment_id: 0,
                runs: plans.iter().map(|p| run_spec_to_wire(0, p)).collect(),
            }));
        }
        let master = Arc::clone(&self.master);
        let created = tokio::task::spawn_blocking(move || {
            let (exp, ids) = master
                .store
                .create_experiment(&spec.name, spec.seed, &r.toml, &plans, super::CODE_VERSION, &master.fingerprint)
                .map_err(store_status)?;
            for (&id, plan) in ids.iter().zip(&plans) {
                master.load_run(id, plan.clone(), 0, RunState::Running, "").map_err(|e| Status::internal(e.to_string()))?;
            }
            tracing::info!(experiment = exp, runs = ids.len(), name = %spec.name, "experiment created");
            Ok::<_, Status>((exp, ids, plans))
        })
        .await
        .map_err(|e| Status::internal(e.to_string()))??;
        self.master.pump();
        let (exp, ids, plans) = created;
        Ok(Response::new(v1::CreateExperimentResponse {
            experiment_id: exp,
            runs: ids
                .iter()
                .zip(&plans)
                .map(|(&id, p)| run_spec_to_wire(id, p))
                .collect(),
        }))
    }

    async fn list_experiments(
        &self,
        _req: Request<v1::ListExperimentsRequest>,
    ) -> Result<Response<v1::ListExperimentsResponse>, Status> {
        let rows = self.master.store.experiments().map_err(store_status)?;
        Ok(Response::new(v1::ListExperimentsResponse {
            experiments: rows.into_iter().map(experiment_to_wire).collect(),
        }))
    }

    async fn list_runs(
        &self,
        req: Request<v1::ListRunsRequest>,
    ) -> Result<Response<v1::ListRunsResponse>, Status> {
        let r = req.into_inner();
        let domain = (r.domain != 0)
            .then(|| proto::domain_from_wire(r.domain, "domain"))
            .transpose();
        let method = (r.method != 0)
            .then(|| proto::method_from_wire(r.method, "method"))
            .transpose();
        let (domain, method) = (
            domain.map_err(|e| Status::invalid_argument(e.to_string()))?,
            method.map_err(|e| Status::invalid_argument(e.to_string()))?,
        );
        let state = (r.state != 0)
            .then(|| run_state_from_wire(r.state, "state"))
            .transpose()
            .map_err(|e| Status::invalid_argument(e.to_string()))?;
        let store = &self.master.store;
        let rows = store
            .runs((r.experiment_id != 0).then_some(r.experiment_id))
            .map_err(store_status)?;
        let quarantine = store.any_quarantine().map_err(store_status)?;
        let runs = rows
            .iter()
            .filter(|x| domain.is_none_or(|d| x.plan.domain == d))
            .filter(|x| method.is_none_or(|m| x.plan.method == m))
            .filter(|x| state.is_none_or(|s| x.state == s))
            .map(|x| self.status(x, quarantine))
            .collect::<Result<_, _>>()?;
        Ok(Response::new(v1::ListRunsResponse { runs }))
    }

    async fn get_run(
        &self,
        req: Request<v1::GetRunRequest>,
    ) -> Result<Response<v1::RunStatus>, Status> {
        let id = need_id(req.get_ref().run_id, "run_id")?;
        Ok(Response::new(self.single_status(id)?))
    }

    type WatchRunStream = SummaryStream;

    async fn watch_run(
        &self,
        req: Request<v1::WatchRunRequest>,
    ) -> Result<Response<SummaryStream>, Status> {
        let r = req.into_inner();
        let id = need_id(r.run_id, "run_id")?;
        let mut live = self.master.events.subscribe();
        let row = self.run_row(id)?;
        let stored = self
            .master
            .store
            .generations(id, r.from_generation.max(1))
            .map_err(store_status)?;
        let (tx, rx) = tokio::sync::mpsc::channel(256);
        let final_state = row.state.is_final().then_some(row.state);
        let last_state = row.state;
        tokio::spawn(async move {
            let mut last = 0;
            let n = stored.len();
            for (i, g) in stored.into_iter().enumerate() {
                last = g.generation;
                let state = if i + 1 == n {
                    last_state
                } else {
                    RunState::Running
                };
                let s = summary_to_wire(id, &g, state);
                if tx.send(Ok(s)).await.is_err() {
                    return;
                }
            }
            if final_state.is_some() {
                return;
            }
            loop {
                match live.recv().await {
                    Ok(s) if s.run_id == id && s.generation > last => {
                        last = s.generation;
                        let end = s.state == v1::RunState::Done as i32
                            || s.state == v1::RunState::Cancelled as i32;
                        if tx.send(Ok(s)).await.is_err() || end {
                            return;
                        }
                    }
                    Ok(_) => {}
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                    Err(_) => return,
                }
            }
        });
        Ok(Response::new(
            Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx)) as SummaryStream,
        ))
    }

    async fn get_champion(
        &self,
        req: Request<v1::GetChampionRequest>,
    ) -> Result<Response<v1::Champion>, Status> {
        let r = req.into_inner();
        let id = need_id(r.run_id, "run_id")?;
        let row = self.run_row(id)?;
        let (generation, json, _steps) = self
            .master
            .store
            .champion(id, r.generation)
            .map_err(store_status)?
            .ok_or_else(|| {
                if r.generation == 0 {
                    Status::not_found(format!("run {id} has no completed generation yet"))
                } else {
                    Status::not_found(format!("run {id} has no generation {}", r.generation))
                }
            })?;
        let plan = row.plan;
        let genome_json = json.clone();
        let evaluation = tokio::task::spawn_blocking(move || {
            let g = Genome::from_json(&json, &GenomeLimits::default())
                .map_err(|e| Status::internal(e.to_string()))?;
            common::evaluate::evaluate(&g, plan.domain, plan.method, plan.profile, false)
                .map_err(|e| Status::internal(e.to_string()))
        })
        .await
        .map_err(|e| Status::internal(e.to_string()))??;
        Ok(Response::new(v1::Champion {
            run_id: id,
            generation,
            genome_json,
            evaluation: Some(proto::evaluation_to_wire(&evaluation)),
        }))
    }

    async fn cancel_run(
        &self,
        req: Request<v1::CancelRunRequest>,
    ) -> Result<Response<v1::RunStatus>, Status> {
        self.auth(&req)?;
        let id = need_id(req.get_ref().run_id, "run_id")?;
        let row = self.run_row(id)?;
        if row.state.is_final() {
            return Err(Status::failed_precondition(format!(
                "run {id} is already {}",
                row.state.as_str()
            )));
        }
        self.cancel(&row)?;
        Ok(Response::new(self.single_status(id)?))
    }

    async fn resume_run(
        &self,
        req: Request<v1::ResumeRunRequest>,
    ) -> Result<Response<v1::RunStatus>, Status> {
        self.auth(&req)?;
        let id = need_id(req.get_ref().run_id, "run_id")?;
        let row = self.run_row(id)?;
        match row.state {
            RunState::Paused => {
                self.master
                    .store
                    .set_state(id, RunState::Running, "")
                    .map_err(store_status)?;
                self.master.sched.lock().expect("scheduler lock").resume(id);
            }
            RunState::Cancelled => {
                self.master
                    .store
                    .set_state(id, RunState::Running, "")
                    .map_err(store_status)?;
                self.master
                    .load_run(id, row.plan.clone(), row.evaluations, RunState::Running, "")
                    .map_err(|e| Status::internal(e.to_string()))?;
            }
            other => {
                return Err(Status::failed_precondition(format!(
                    "run {id} is {}; only paused or cancelled runs can be resumed",
                    other.as_str()
                )));
            }
        }
        self.master.pump();
        Ok(Response::new(self.single_status(id)?))
    }

    async fn cancel_experiment(
        &self,
        req: Request<v1::CancelExperimentRequest>,
    ) -> Result<Response<v1::Experiment>, Status> {
        self.auth(&req)?;
        let id = need_id(req.get_ref().experiment_id, "experiment_id")?;
        self.master
            .store
            .cancel_experiment(id)
            .map_err(store_status)?;
        for row in self.master.store.runs(Some(id)).map_err(store_status)? {
            if !row.state.is_final() {
                self.cancel(&row)?;
            }
        }
        let e = self
            .master
            .store
            .experiments()
            .map_err(store_status)?
            .into_iter()
            .find(|e| e.id == id)
            .ok_or_else(|| Status::not_found(format!("experiment {id} does not exist")))?;
        Ok(Response::new(experiment_to_wire(e)))
    }

    async fn list_workers(
        &self,
        _req: Request<v1::ListWorkersRequest>,
    ) -> Result<Response<v1::ListWorkersResponse>, Status> {
        let s = self.master.sched.lock().expect("scheduler lock");
        let workers = s
            .workers()
            .map(|w| worker_to_wire(w, s.worker_leases(w.id)))
            .collect();
        let quarantined = s
            .quarantined()
            .map(|q| v1::QuarantinedWorker {
                name: q.name.clone(),
                reason: q.reason.clone(),
            })
            .collect();
        Ok(Response::new(v1::ListWorkersResponse {
            workers,
            quarantined,
        }))
    }

    async fn release_worker(
        &self,
        req: Request<v1::ReleaseWorkerRequest>,
    ) -> Result<Response<v1::ReleaseWorkerResponse>, Status> {
        self.auth(&req)?;
        let name = &req.get_ref().name;
        if name.is_empty() {
            return Err(Status::invalid_argument("name must be set"));
        }
        let quarantined = self
            .master
            .sched
            .lock()
            .expect("scheduler lock")
            .quarantined()
            .any(|q| q.name == *name);
        if quarantined {
            // Stored first: a release that is not stored would be undone by
            // the next restart.
            self.master
                .store
                .release_quarantine(name)
                .map_err(store_status)?;
        }
        let released = quarantined
            && self
                .master
                .sched
                .lock()
                .expect("scheduler lock")
                .release(name);
        if released {
            tracing::warn!(worker = %name, "quarantined worker released by an operator");
            self.master.pump();
        }
        Ok(Response::new(v1::ReleaseWorkerResponse { released }))
    }
}
