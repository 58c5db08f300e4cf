//! The Work service: one bidirectional stream per worker (`Session`).
//!
//! The first message must be Hello with this master's protocol version
//! and evaluation fingerprint (FAILED_PRECONDITION otherwise); the master
//! answers Welcome, then streams leases. A malformed or invalid message
//! ends the stream with INVALID_ARGUMENT and requeues the worker's leases.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use proto::{PROTOCOL_VERSION, encoded, v1};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

use super::Master;
use crate::scheduler::ResultOutcome;

/// Most slots a worker may announce.
pub const MAX_SLOTS: u32 = 4096;

/// The Work service.
pub struct WorkService {
    master: Arc<Master>,
}

impl WorkService {
    /// The service over shared master state.
    pub fn new(master: Arc<Master>) -> WorkService {
        WorkService { master }
    }
}

type MasterStream =
    Pin<Box<dyn Stream<Item = Result<encoded::MasterMessage, Status>> + Send + 'static>>;

#[tonic::async_trait]
impl proto::encoded::work_server::Work for WorkService {
    type SessionStream = MasterStream;

    async fn session(
        &self,
        req: Request<Streaming<encoded::WorkerMessage>>,
    ) -> Result<Response<MasterStream>, Status> {
        super::auth::check(self.master.token.as_deref(), &req)?;
        if self.master.is_draining() {
            return Err(Status::unavailable("the master is shutting down"));
        }
        let mut inbound = req.into_inner();
        let first = inbound
            .message()
            .await?
            .ok_or_else(|| Status::invalid_argument("the stream closed before Hello"))?;
        let Some(encoded::WorkerBody::Hello(hello)) = first.body else {
            return Err(Status::invalid_argument(
                "the first message of a session must be Hello",
            ));
        };
        if hello.protocol_version != PROTOCOL_VERSION {
            return Err(Status::failed_precondition(format!(
                "Hello.protocol_version is {}, this master speaks {PROTOCOL_VERSION}: upgrade the worker or the master",
                hello.protocol_version
            )));
        }
        if hello.fingerprint != self.master.fingerprint {
            return Err(Status::failed_precondition(format!(
                "Hello.fingerprint {} differs from the master's {}: this worker computes different evaluation bits \
                 (another build, libm or platform) and would fork run histories",
                hello.fingerprint, self.master.fingerprint
            )));
        }
        if hello.slots == 0 || hello.slots > MAX_SLOTS {
            return Err(Status::invalid_argument(format!(
                "Hello.slots is {}; must be 1 to {MAX_SLOTS}",
                hello.slots
            )));
        }
        if hello.name.len() > 256 {
            return Err(Status::invalid_argument(
                "Hello.name is longer than 256 bytes",
            ));
        }
        let (tx, rx) = mpsc::channel(1024);
        let id = self.master.sched.lock().expect("scheduler lock").connect(
            hello.name.clone(),
            hello.slots as usize,
            hello.code_version.clone(),
            tx.clone(),
            Instant::now(),
        );
        let heartbeat_ms = self
            .master
            .sched
            .lock()
            .expect("scheduler lock")
            .config
            .heartbeat
            .as_millis() as u32;
        let welcome = encoded::MasterMessage {
            body: Some(encoded::Body::Welcome(v1::Welcome {
                worker_id: id.to_string(),
                heartbeat_ms,
            })),
        };
        tx.send(Ok(welcome))
            .await
            .map_err(|_| Status::unavailable("the stream closed"))?;
        tracing::info!(worker = id, name = %hello.name, slots = hello.slots, "worker connected");
        self.master.pump();
        let master = Arc::clone(&self.master);
        tokio::spawn(async move {
            let reason = loop {
                let msg = match inbound.next().await {
                    Some(Ok(m)) => m,
                    Some(Err(e)) => break format!("stream error: {}", e.message()),
                    None => break "stream closed".to_string(),
                };
                master
                    .sched
                    .lock()
                    .expect("scheduler lock")
                    .seen(id, Instant::now());
                if let Err(status) = handle(&master, id, msg) {
                    let _ = tx.send(Err(status.clone())).await;
                    break format!("closed: {}", status.message());
                }
            };
            tracing::info!(worker = id, %reason, "worker disconnected; requeueing its leases");
            master.sched.lock().expect("scheduler lock").disconnect(id);
            master.pump();
        });
        Ok(Response::new(
            Box::pin(ReceiverStream::new(rx)) as MasterStream
        ))
    }
}

fn handle(master: &Arc<Master>, worker: u64, msg: encoded::WorkerMessage) -> Result<(), Status> {
    match msg.body {
        Some(encoded::WorkerBody::Result(r)) => {
            let outcome =
                master
                    .sched
                    .lock()
                    .expect("scheduler lock")
                    .result(worker, r, Instant::now());
            match outcome {
                ResultOutcome::Accepted => master.pump(),
                ResultOutcome::Completed(run) => {
                    master.advance(run);
                    master.pump();
                }
                ResultOutcome::Stale => tracing::debug!(worker, "stale result ignored"),
                ResultOutcome::Invalid(reason) => {
                    tracing::warn!(worker, %reason, "invalid result; closing the worker");
                    return Err(Status::invalid_argument(format!("Result: {reason}")));
                }
            }
        }
        Some(encoded::WorkerBody::Reject(r)) => {
            tracing::warn!(worker, lease = r.lease_id, reason = %r.reason, "worker rejected a lease");
            master
                .sched
                .lock()
                .expect("scheduler lock")
                .reject(worker, r.lease_id, r.attempt, &r.reason);
            master.pump();
        }
        Some(encoded::WorkerBody::Heartbeat(_)) => {}
        Some(encoded::WorkerBody::Hello(_)) => {
            return Err(Status::invalid_argument(
                "Hello may only be the first message of a session",
            ));
        }
        None => return Err(Status::invalid_argument("WorkerMessage has no body")),
    }
    Ok(())
}
