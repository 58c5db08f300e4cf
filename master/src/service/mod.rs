//! The gRPC master: shared state, run recovery, generation application, and
//! the server that serves Control, Work, health and reflection on one port.
//!
//! [`Master`] ties the [`Store`] (what survives a restart) to the
//! [`Scheduler`] (what is in flight). Completed generations are applied by
//! a pool of apply threads, one per core, runs in parallel: the run
//! reproduces, serialises its step (results, summary, champion, and every
//! few generations a snapshot) and encodes its next genomes; the one
//! [`Writer`] commits the step, shared with other runs' steps, and only then
//! schedules the run's next generation. At start every unfinished run is
//! rebuilt from its snapshot and the results logged since, in parallel
//! across runs.

pub mod auth;
pub mod control;
pub mod live;
pub mod work;
pub mod writer;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use proto::{FILE_DESCRIPTOR_SET, v1};
use tokio::net::TcpListener;
use tokio::sync::broadcast;
use tokio_stream::wrappers::TcpListenerStream;
use tonic::transport::{Identity, Server, ServerTlsConfig};

use crate::experiment::RunPlan;
use crate::genomes::WireGenomes;
use crate::run::{Run, RunState, encode_results};
use crate::scheduler::{Completed, Scheduler, SchedulerConfig};
use crate::store::{GenerationWrite, SnapshotWrite, StepWrite, Store, StoreError};
use writer::Writer;

/// The code version stored with every run.
pub const CODE_VERSION: &str = env!("CARGO_PKG_VERSION");
/// Largest message the master accepts (a Result is a few kB per genome).
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// What the master knows about a run beyond its Run state.
#[derive(Debug, Clone)]
pub struct RunMeta {
    /// Its plan.
    pub plan: RunPlan,
    /// Evaluations done, all generations.
    pub evaluations: u64,
    /// When this process started scheduling it, and at which generation.
    pub started: (Instant, u32),
    /// The step of its latest stored snapshot, and when this process
    /// wrote one (or loaded the run).
    pub snapshot: (u32, Instant),
    /// The champion of its latest row this process stored: its genome id
    /// and JSON, which the next row shares while the champion stays.
    pub champion: Option<(u64, Arc<str>)>,
}

/// How often a run's full state is stored; between snapshots only each
/// step's results are (`docs/reliability.md`). Recovery replays at most
/// this many steps per run.
#[derive(Debug, Clone, Copy)]
pub struct SnapshotPolicy {
    /// A snapshot at least every this many steps (at least 1).
    pub generations: u32,
    /// And at least this often per run.
    pub interval: Duration,
}

impl Default for SnapshotPolicy {
    fn default() -> Self {
        SnapshotPolicy {
            generations: 25,
            interval: Duration::from_secs(60),
        }
    }
}

/// The master's shared state.
pub struct Master {
    /// Persistence.
    pub store: Arc<Store>,
    /// In-flight work.
    pub sched: Mutex<Scheduler>,
    /// Run metadata by id, for runs this process schedules.
    pub meta: Mutex<HashMap<u64, RunMeta>>,
    /// The master's evaluation fingerprint.
    pub fingerprint: String,
    /// Required bearer token, if any.
    pub token: Option<String>,
    /// Per-generation summaries for WatchRun.
    pub events: broadcast::Sender<v1::GenerationSummary>,
    writer: Writer,
    applier: std::sync::mpsc::Sender<u64>,
    snapshots: SnapshotPolicy,
    compression: WorkCompression,
    /// Generations being applied right now (reproduction, speciation,
    /// encoding), for `mbh_applies_concurrent_total`.
    applying: std::sync::atomic::AtomicUsize,
    draining: AtomicBool,
}

/// Counts one generation's apply in [`Master::applying`] while it lives.
struct Applying<'a>(&'a std::sync::atomic::AtomicUsize);

impl<'a> Applying<'a> {
    fn start(count: &'a std::sync::atomic::AtomicUsize) -> Applying<'a> {
        let others = count.fetch_add(1, Ordering::SeqCst);
        metrics::counter!("mbh_applies_total").increment(1);
        if others > 0 {
            // Another run's generation is being applied on another thread.
            metrics::counter!("mbh_applies_concurrent_total").increment(1);
        }
        Applying(count)
    }
}

impl Drop for Applying<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// A step applied in memory, waiting for its transaction.
struct Applied {
    run: Run,
    /// The next generation's wire genomes (None: the run is done).
    genomes: Option<WireGenomes>,
    record: Option<crate::run::GenerationRecord>,
    state: RunState,
    evaluations: u64,
    snapshotted: Option<u32>,
    /// The stored row's champion (id and JSON), for the run's next row.
    champion: Option<(u64, Arc<str>)>,
}

/// How to serve.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The SQLite file.
    pub db: PathBuf,
    /// Bearer token (None: no authentication).
    pub token: Option<String>,
    /// TLS certificate and key (PEM).
    pub tls: Option<(PathBuf, PathBuf)>,
    /// Prometheus metrics address.
    pub metrics: Option<SocketAddr>,
    /// Scheduler knobs.
    pub scheduler: SchedulerConfig,
    /// When runs' full states are stored.
    pub snapshots: SnapshotPolicy,
    /// How Work messages to workers are compressed.
    pub compression: WorkCompression,
}

/// Compression of the master's Work messages (leases) to workers.
///
/// Negotiated as gRPC does it: a worker advertises what it can read
/// (`grpc-accept-encoding`; this project's workers accept gzip and zstd),
/// and the master compresses only for a worker that can read it. Results
/// (a few dozen bytes per evaluation) are never compressed. Off by default:
/// on loopback and on a LAN it costs master CPU and saves nothing that
/// matters; it pays when the link, not the master, is the limit
/// (`docs/performance.md`, wire bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum WorkCompression {
    /// Uncompressed.
    #[default]
    None,
    /// gzip (level 6, tonic's).
    Gzip,
    /// zstd (level 3, tonic's).
    Zstd,
}

impl WorkCompression {
    /// tonic's encoding, if any.
    pub fn encoding(self) -> Option<tonic::codec::CompressionEncoding> {
        match self {
            WorkCompression::None => None,
            WorkCompression::Gzip => Some(tonic::codec::CompressionEncoding::Gzip),
            WorkCompression::Zstd => Some(tonic::codec::CompressionEncoding::Zstd),
        }
    }
}

/// Why the master could not start or serve.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The database.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A stored run that cannot be continued.
    #[error("run {run}: {detail}")]
    Run { run: u64, detail: String },
    /// TLS files.
    #[error("TLS: {0}")]
    Tls(String),
    /// The server.
    #[error("server: {0}")]
    Transport(String),
    /// Metrics.
    #[error("metrics on {addr}: {detail}")]
    Metrics { addr: SocketAddr, detail: String },
    /// The writer thread.
    #[error("cannot start the database writer: {0}")]
    Writer(std::io::Error),
}

fn now() -> Instant {
    Instant::now()
}

impl Master {
    /// Opens the store and reloads every unfinished run (in parallel: each
    /// replays its results since its snapshot).
    pub fn open(opts: &ServeOptions) -> Result<Arc<Master>, ServeError> {
        let store = Arc::new(Store::open(&opts.db)?);
        let fingerprint = common::fingerprint::fingerprint();
        let (events, _) = broadcast::channel(4096);
        let (applier, applications) = std::sync::mpsc::channel();
        // Quarantined names stay quarantined across restarts.
        let mut sched = Scheduler::new(opts.scheduler.clone());
        for (name, reason) in store.quarantines()? {
            tracing::warn!(worker = %name, %reason, "worker name quarantined (`master release` lets it work)");
            sched.restore_quarantine(crate::scheduler::Quarantine { name, reason });
        }
        let master = Arc::new(Master {
            writer: Writer::start(Arc::clone(&store)).map_err(ServeError::Writer)?,
            applier,
            store,
            sched: Mutex::new(sched),
            meta: Mutex::new(HashMap::new()),
            fingerprint,
            token: opts.token.clone(),
            events,
            snapshots: SnapshotPolicy {
                generations: opts.snapshots.generations.max(1),
                ..opts.snapshots
            },
            compression: opts.compression,
            applying: Default::default(),
            draining: AtomicBool::new(false),
        });
        master.start_appliers(applications)?;
        let rows: Vec<_> = master
            .store
            .runs(None)?
            .into_iter()
            .filter(|r| {
                matches!(
                    r.state,
                    RunState::Running | RunState::Pending | RunState::Paused
                )
            })
            .collect();
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(rows.len())
            .max(1);
        let next = std::sync::atomic::AtomicUsize::new(0);
        let failed = Mutex::new(None);
        std::thread::scope(|scope| {
            for _ in 0..threads {
                scope.spawn(|| {
                    while let Some(row) = rows.get(next.fetch_add(1, Ordering::Relaxed)) {
                        let loaded = master.load_run(
                            row.id,
                            row.plan.clone(),
                            row.evaluations,
                            row.state,
                            &row.pause_reason,
                        );
                        if let Err(e) = loaded {
                            failed.lock().expect("error slot").get_or_insert(e);
                        }
                    }
                });
            }
        });
        if let Some(e) = failed.into_inner().expect("error slot") {
            return Err(e);
        }
        Ok(master)
    }

    /// Starts scheduling a stored run: its snapshot (or generation 0) and
    /// then every result set logged since, replayed.
    pub fn load_run(
        &self,
        id: u64,
        plan: RunPlan,
        evaluations: u64,
        state: RunState,
        reason: &str,
    ) -> Result<(), ServeError> {
        let bad = |e: crate::run::RunError| ServeError::Run {
            run: id,
            detail: e.to_string(),
        };
        let mut run = match self.store.checkpoint(id)? {
            Some(bytes) => Run::restore_bytes(&bytes).map_err(bad)?,
            None => {
                Run::new(plan.domain, plan.method, plan.config.clone(), plan.seed).map_err(bad)?
            }
        };
        let snapshot_step = run.step();
        let log = self.store.results_from(id, snapshot_step)?;
        run.replay(log.iter().map(|(k, b)| (*k, b.as_slice())))
            .map_err(bad)?;
        let generation = run.generation();
        let mut s = self.sched.lock().expect("scheduler lock");
        s.add_run(id, run, plan.profile);
        if state == RunState::Paused {
            s.pause(id, reason.to_string());
        }
        drop(s);
        self.meta.lock().expect("meta lock").insert(
            id,
            RunMeta {
                plan,
                evaluations,
                started: (now(), generation),
                snapshot: (snapshot_step, now()),
                champion: None,
            },
        );
        Ok(())
    }

    /// Hands out work to idle workers.
    pub fn pump(&self) {
        if self.draining.load(Ordering::SeqCst) {
            return;
        }
        self.sched.lock().expect("scheduler lock").pump(now());
    }

    /// Applies a completed generation of `run_id` on one of the apply threads.
    pub fn advance(self: &Arc<Self>, run_id: u64) {
        let _ = self.applier.send(run_id);
    }

    /// One apply thread per core: completed generations of different runs
    /// are applied in parallel, and never more at once than there are cores
    /// (each holds its run's populations and encodings while it works).
    /// The threads hold the master weakly and end with it.
    fn start_appliers(
        self: &Arc<Self>,
        applications: std::sync::mpsc::Receiver<u64>,
    ) -> Result<(), ServeError> {
        let applications = Arc::new(Mutex::new(applications));
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        for k in 0..threads {
            let (master, applications) = (Arc::downgrade(self), Arc::clone(&applications));
            std::thread::Builder::new()
                .name(format!("mbh-apply-{k}"))
                .spawn(move || {
                    loop {
                        let next = applications.lock().expect("apply queue").recv();
                        let (Ok(run_id), Some(master)) = (next, master.upgrade()) else {
                            return;
                        };
                        let applied =
                            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                                master.apply_generation(run_id)
                            }));
                        if applied.is_err() {
                            tracing::error!(run = run_id, "applying a generation panicked");
                        }
                    }
                })
                .map_err(ServeError::Writer)?;
        }
        Ok(())
    }

    fn apply_generation(self: &Arc<Self>, run_id: u64) {
        let taken = self
            .sched
            .lock()
            .expect("scheduler lock")
            .take_completed(run_id);
        let Some(Completed {
            mut run,
            results,
            contributors,
            wire,
        }) = taken
        else {
            return;
        };
        let _applying = Applying::start(&self.applying);
        let n = results.len() as u64;
        let Some(meta) = self.meta.lock().expect("meta lock").get(&run_id).cloned() else {
            return;
        };
        let step = run.step();
        let logged = encode_results(&results);
        let record = match run.next_generation(results) {
            Ok(r) => r,
            Err(e) => {
                self.pause_run(run_id, format!("evolution failed: {e}"));
                return;
            }
        };
        let evaluations = meta.evaluations + n;
        let plan = &meta.plan;
        let done = record.as_ref().is_some_and(|r| {
            r.stats.generation >= plan.generations
                || plan
                    .stop_at_fitness
                    .is_some_and(|s| r.stats.champion_fitness >= s)
        });
        let state = if done {
            RunState::Done
        } else {
            RunState::Running
        };
        // A finished run's last state is always stored whole, so a done run
        // has a snapshot and no log.
        let (snapshot_step, snapshot_at) = meta.snapshot;
        let snapshot_due = done
            || run.step() - snapshot_step >= self.snapshots.generations
            || snapshot_at.elapsed() >= self.snapshots.interval;
        // The next generation's wire genomes, encoded here rather than
        // under the scheduler's lock; a snapshot takes its genomes' bytes
        // from them (a done run, always snapshotted, needs them only for
        // that).
        let next = WireGenomes::next(&run, &wire);
        drop(wire);
        let snapshot = snapshot_due.then(|| SnapshotWrite::with_wire(&run, &next));
        let snapshotted = snapshot.as_ref().map(|s| s.step);
        let write = StepWrite {
            run_id,
            step,
            results: logged,
            generation: record
                .as_ref()
                .map(|r| GenerationWrite::after(r, meta.champion.as_ref())),
            snapshot,
            state,
            evaluations_total: evaluations,
            contributors,
        };
        let genomes = (!done).then_some(next);
        let champion = write
            .generation
            .as_ref()
            .map(|g| (g.champion_id, Arc::clone(&g.champion_json)));
        let applied = Applied {
            run,
            genomes,
            record,
            state,
            evaluations,
            snapshotted,
            champion,
        };
        let master = Arc::clone(self);
        self.writer.submit(
            write,
            Box::new(move |stored| master.stored(run_id, stored, applied)),
        );
    }

    /// A step's transaction ended: schedule the run's next generation and
    /// publish the summary, or, if it was not stored, rebuild the run from
    /// the database and pause it. Runs on the writer thread.
    fn stored(&self, run_id: u64, stored: Result<(), String>, applied: Applied) {
        if let Err(e) = stored {
            self.reload_paused(run_id, format!("database write failed: {e}"));
            return;
        }
        let Applied {
            run,
            genomes,
            record,
            state,
            evaluations,
            snapshotted,
            champion,
        } = applied;
        if let Some(m) = self.meta.lock().expect("meta lock").get_mut(&run_id) {
            m.evaluations = evaluations;
            if let Some(k) = snapshotted {
                m.snapshot = (k, now());
            }
            if champion.is_some() {
                m.champion = champion;
            }
        }
        {
            let mut s = self.sched.lock().expect("scheduler lock");
            if record.is_some() {
                s.counters.generations_applied += 1;
            }
            match genomes {
                None => {
                    s.remove_run(run_id);
                }
                Some(genomes) => s.install(run_id, run, genomes),
            }
            if !self.draining.load(Ordering::SeqCst) {
                s.pump(now());
            }
        }
        let Some(record) = record else {
            // Generation 0 (initialisation) has no summary.
            return;
        };
        if state == RunState::Done {
            tracing::info!(
                run = run_id,
                generation = record.stats.generation,
                fitness = record.stats.champion_fitness,
                "run done"
            );
        }
        let _ = self
            .events
            .send(crate::wire::summary_to_wire(run_id, &record.stats, state));
    }

    /// A step could not be stored: the run in memory is ahead of the
    /// database, so it is rebuilt from the database (snapshot and log) and
    /// paused; ResumeRun continues it from there.
    fn reload_paused(&self, run_id: u64, reason: String) {
        tracing::error!(run = run_id, reason = %reason, "could not store a step; reloading and pausing the run");
        self.sched
            .lock()
            .expect("scheduler lock")
            .remove_run(run_id);
        self.meta.lock().expect("meta lock").remove(&run_id);
        if let Err(e) = self.store.set_state(run_id, RunState::Paused, &reason) {
            tracing::error!(run = run_id, error = %e, "could not store the pause");
        }
        let reloaded = self
            .store
            .run(run_id)
            .map_err(ServeError::from)
            .and_then(|row| {
                self.load_run(run_id, row.plan, row.evaluations, RunState::Paused, &reason)
            });
        if let Err(e) = reloaded {
            tracing::error!(run = run_id, error = %e, "could not reload the run; restart the master to continue it");
        }
    }

    /// Stores a snapshot of every run that is between generations and has
    /// steps since its last one (at shutdown, so that a restart replays
    /// nothing). Returns how many were written.
    pub fn snapshot_idle(&self) -> Result<usize, StoreError> {
        let due: Vec<(u64, SnapshotWrite)> = {
            let s = self.sched.lock().expect("scheduler lock");
            let meta = self.meta.lock().expect("meta lock");
            s.run_ids()
                .into_iter()
                .filter_map(|id| {
                    let slot = s.run(id)?;
                    let run = slot.run.as_ref()?;
                    (meta.get(&id)?.snapshot.0 < run.step())
                        .then(|| (id, SnapshotWrite::with_wire(run, slot.wire())))
                })
                .collect()
        };
        self.store.write_snapshots(&due)?;
        let mut meta = self.meta.lock().expect("meta lock");
        for (id, snap) in &due {
            if let Some(m) = meta.get_mut(id) {
                m.snapshot = (snap.step, now());
            }
        }
        Ok(due.len())
    }

    /// Pauses a run with a reason (stored and shown by GetRun).
    pub fn pause_run(&self, run_id: u64, reason: String) {
        tracing::warn!(run = run_id, reason = %reason, "run paused");
        self.sched
            .lock()
            .expect("scheduler lock")
            .pause(run_id, reason.clone());
        if let Err(e) = self.store.set_state(run_id, RunState::Paused, &reason) {
            tracing::error!(run = run_id, error = %e, "could not store the pause");
        }
    }

    /// Stops handing out work and asks workers to drain.
    pub fn drain(&self) {
        self.draining.store(true, Ordering::SeqCst);
        self.sched
            .lock()
            .expect("scheduler lock")
            .drain_all("the master is shutting down");
    }

    /// Whether the master is shutting down.
    pub fn is_draining(&self) -> bool {
        self.draining.load(Ordering::SeqCst)
    }

    /// Ends every worker session (they reconnect elsewhere or later).
    pub fn close_sessions(&self) {
        self.sched
            .lock()
            .expect("scheduler lock")
            .close_all(tonic::Status::unavailable("the master is shutting down"));
    }

    /// Leases still out.
    pub fn live_leases(&self) -> usize {
        self.sched.lock().expect("scheduler lock").live_leases()
    }

    fn tick(self: &Arc<Self>) {
        let mut s = self.sched.lock().expect("scheduler lock");
        let gone = s.expire(now());
        for w in gone {
            tracing::warn!(
                worker = w,
                "worker silent for too long; its leases were requeued"
            );
        }
        // Audits whose only possible auditors left: skipped, and the
        // generations they held back are applied.
        let settled = s.settle_audits();
        let quarantines = s.take_quarantines();
        for q in &quarantines {
            tracing::error!(
                worker = %q.name,
                reason = %q.reason,
                "worker quarantined: no more work until `master release`; its results for \
                 generations not yet applied are evaluated again"
            );
        }
        // Pauses decided by the scheduler (failures on 3 workers) are stored here.
        let paused: Vec<(u64, String)> = s
            .run_ids()
            .into_iter()
            .filter_map(|id| s.run(id).and_then(|r| r.paused.clone().map(|p| (id, p))))
            .collect();
        if !self.draining.load(Ordering::SeqCst) {
            s.pump(now());
        }
        crate::metrics::record(&s);
        drop(s);
        for run in settled {
            self.advance(run);
        }
        for q in quarantines {
            if let Err(e) = self.store.put_quarantine(&q.name, &q.reason) {
                tracing::error!(worker = %q.name, error = %e, "cannot store the quarantine");
            }
        }
        for (id, reason) in paused {
            if let Ok(row) = self.store.run(id)
                && row.state == RunState::Running
            {
                let _ = self.store.set_state(id, RunState::Paused, &reason);
            }
        }
    }
}

/// Accepted connections with TCP_NODELAY: leases and results are small
/// messages, and Nagle's algorithm with delayed ACKs would add ~40 ms to
/// every round trip (measured: workers idle half the time without it).
fn incoming(
    listener: TcpListener,
) -> impl tokio_stream::Stream<Item = std::io::Result<tokio::net::TcpStream>> {
    use tokio_stream::StreamExt;
    TcpListenerStream::new(listener).map(|s| {
        if let Ok(s) = &s {
            let _ = s.set_nodelay(true);
        }
        s
    })
}

/// Serves until `shutdown` resolves, then drains (bounded) and returns.
pub async fn serve(
    master: Arc<Master>,
    listener: TcpListener,
    tls: Option<(PathBuf, PathBuf)>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_serving::<v1::control_server::ControlServer<control::ControlService>>()
        .await;
    health
        .set_serving::<proto::encoded::work_server::WorkServer<work::WorkService>>()
        .await;
    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| ServeError::Transport(e.to_string()))?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()
        .map_err(|e| ServeError::Transport(e.to_string()))?;
    let control =
        v1::control_server::ControlServer::new(control::ControlService::new(Arc::clone(&master)))
            .max_decoding_message_size(MAX_MESSAGE_BYTES);
    let mut work =
        proto::encoded::work_server::WorkServer::new(work::WorkService::new(Arc::clone(&master)))
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(64 << 20);
    if let Some(encoding) = master.compression.encoding() {
        work = work.send_compressed(encoding);
    }
    let mut builder = Server::builder();
    if let Some((cert, key)) = tls {
        let read = |p: &PathBuf| {
            std::fs::read(p)
                .map_err(|e| ServeError::Tls(format!("cannot read {}: {e}", p.display())))
        };
        let identity = Identity::from_pem(read(&cert)?, read(&key)?);
        builder = builder
            .tls_config(ServerTlsConfig::new().identity(identity))
            .map_err(|e| ServeError::Tls(e.to_string()))?;
    }
    let ticker = {
        let master = Arc::clone(&master);
        tokio::spawn(async move {
            let mut t = tokio::time::interval(Duration::from_millis(500));
            loop {
                t.tick().await;
                master.tick();
            }
        })
    };
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let drain_master = Arc::clone(&master);
    let signal = async move {
        shutdown.await;
        tracing::info!("shutting down: draining live leases");
        drain_master.drain();
        let deadline = Instant::now() + Duration::from_secs(30);
        while drain_master.live_leases() > 0 && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        // Let the last generation's write finish, store every idle run
        // whole, then end the sessions so the graceful shutdown does not
        // wait on open streams.
        tokio::time::sleep(Duration::from_millis(300)).await;
        let m = Arc::clone(&drain_master);
        match tokio::task::spawn_blocking(move || m.snapshot_idle()).await {
            Ok(Ok(n)) => tracing::info!(runs = n, "snapshots written"),
            Ok(Err(e)) => tracing::error!(error = %e, "could not write the shutdown snapshots"),
            Err(e) => tracing::error!(error = %e, "the shutdown snapshots panicked"),
        }
        drain_master.close_sessions();
        let _ = stop_tx.send(());
    };
    tokio::spawn(signal);
    let result = builder
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(control)
        .add_service(work)
        .serve_with_incoming_shutdown(incoming(listener), async {
            let _ = stop_rx.await;
        })
        .await
        .map_err(|e| ServeError::Transport(e.to_string()));
    ticker.abort();
    result
}
