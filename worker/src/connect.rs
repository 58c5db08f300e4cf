//! `worker connect`: one Work session at a time with a master, evaluating
//! leases on a thread pool outside the async runtime.
//!
//! The session sends Hello (protocol version, evaluation fingerprint,
//! slots), then answers each Assign with a Result (or a Reject for a
//! genome it cannot read) and sends a Heartbeat every interval the master
//! asked for. When the master goes away the worker reconnects with
//! exponential backoff and jitter; a refusal (wrong protocol, fingerprint
//! or token) is final. On shutdown (SIGTERM) it finishes its live leases,
//! sends their results and exits.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError, mpsc as std_mpsc};
use std::time::{Duration, Instant};

use common::evaluate::evaluate;
use common::genome::GenomeLimits;
use proto::transport::{MAX_CLIENT_MESSAGE_BYTES, Target};
use proto::{PROTOCOL_VERSION, v1};
use tokio::sync::{mpsc, watch};
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Code, Request};

/// Fault injection for the audit tests (never set in normal use): with
/// `N`, the last bit of the fitness of every N-th evaluation this process
/// sends is flipped (1: every one). The fingerprint at Hello is computed
/// apart and stays right, as a worker gone wrong after starting would.
pub const FAULT_FLIP_FITNESS_ENV: &str = "MBH_FAULT_FLIP_FITNESS";

/// Evaluations sent, for [`FAULT_FLIP_FITNESS_ENV`].
static SENT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Applies [`FAULT_FLIP_FITNESS_ENV`] to a result's evaluations about to be
/// sent, and logs the run, generation and how many were flipped (the audit
/// tests' own record of what the worker did).
fn fault(every: Option<u64>, work: &LeaseWork, lease: u64, evaluations: &mut [v1::GenomeResult]) {
    let Some(n) = every else {
        return;
    };
    let mut flipped = 0;
    for e in evaluations.iter_mut().filter_map(|g| g.evaluation.as_mut()) {
        let k = SENT.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        if k.is_multiple_of(n) {
            e.fitness = f64::from_bits(e.fitness.to_bits() ^ 1);
            flipped += 1;
        }
    }
    tracing::warn!(
        run = work.run,
        generation = work.generation,
        lease,
        evaluations = evaluations.len(),
        flipped,
        "fault injection: result sent"
    );
}

/// How a worker connects.
#[derive(Debug, Clone)]
pub struct ConnectOptions {
    /// The master's URL, e.g. `http://127.0.0.1:50051`.
    pub url: String,
    /// Genomes evaluated at once (threads).
    pub slots: usize,
    /// A name shown by `master workers`.
    pub name: String,
    /// Bearer token for the Work service.
    pub token: Option<String>,
    /// CA certificate (PEM) to verify a TLS master.
    pub tls_ca: Option<PathBuf>,
    /// Give up after this many failed connection attempts in a row (None: never).
    pub max_attempts: Option<u32>,
}

/// Why the worker stopped.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    /// The master refused this worker for good.
    #[error("master refused the worker: {0}")]
    Refused(String),
    /// Bad options.
    #[error("{0}")]
    Options(String),
    /// No master could be reached.
    #[error("could not reach the master at {url} after {attempts} attempts: {last}")]
    Unreachable {
        url: String,
        attempts: u32,
        last: String,
    },
}

/// One lease in the pool: the evaluation threads fill its results, and the
/// thread that finishes its last genome hands it to the async side.
///
/// Why once per lease and not once per genome: every message into the
/// runtime wakes a parked tokio thread, two context switches and a futex
/// call. Measured on a 2-vCPU VM (AMD EPYC, `master run --local-workers 1
/// --slots 1`, dual task 1M, perf samples of generations 5 to 45): about 30
/// us of CPU per genome went to those wake-ups, a seventh of the whole
/// process, while a lease holds up to `SchedulerConfig::max_batch` genomes.
/// (That was with the other core idle; with every core busy a wake-up is
/// cheaper, and two `worker connect` processes on two cores measured the
/// same CPU per genome before and after: docs/performance.md section 6.)
///
/// Lease ids are a master's: one restarted from its database numbers its
/// leases from 1 again (a CI run once saw a worker panic on "index 37, len
/// 1" when results were matched by id). So each job holds its own lease,
/// a finished lease is matched to the session's table by identity
/// ([`Arc::ptr_eq`]) as well as by id, and a job of a revoked lease is
/// skipped unevaluated. A session's leases are revoked when it ends
/// ([`Held`]), so no session counter is needed: a lease of an earlier
/// session is both revoked and absent from this session's table.
struct PoolLease {
    id: u64,
    /// Set when the master revokes the lease: its queued genomes are skipped.
    revoked: AtomicBool,
    /// Genomes not evaluated yet.
    left: AtomicUsize,
    /// Evaluation time summed over its genomes.
    micros: AtomicU64,
    /// Each genome's evaluation, or why it could not be read.
    results: Mutex<Vec<Option<Result<v1::Evaluation, String>>>>,
}

impl PoolLease {
    fn new(id: u64, n: usize) -> PoolLease {
        PoolLease {
            id,
            revoked: AtomicBool::new(false),
            left: AtomicUsize::new(n),
            micros: AtomicU64::new(0),
            results: Mutex::new(vec![None; n]),
        }
    }

    /// Marks the lease revoked: its genomes still queued are skipped.
    fn revoke(&self) {
        self.revoked.store(true, Ordering::Release);
    }

    /// The results, taken out (each genome's once the lease is finished).
    fn take_results(&self) -> Vec<Option<Result<v1::Evaluation, String>>> {
        // A poisoned lock only means an evaluation thread panicked
        // elsewhere; the vector itself is whole.
        std::mem::take(&mut *self.results.lock().unwrap_or_else(PoisonError::into_inner))
    }
}

/// One genome to evaluate.
struct Job {
    lease: Arc<PoolLease>,
    index: usize,
    genome: v1::Genome,
    domain: common::Domain,
    method: common::Method,
    profile: common::ProfileKind,
}

/// Evaluation threads fed from a channel; each finished lease comes back
/// to the async side once (see [`PoolLease`]).
struct Pool {
    jobs: std_mpsc::Sender<Job>,
}

impl Pool {
    fn new(slots: usize, done: mpsc::UnboundedSender<Arc<PoolLease>>) -> Pool {
        let (tx, rx) = std_mpsc::channel::<Job>();
        let rx = Arc::new(Mutex::new(rx));
        for i in 0..slots {
            let rx = Arc::clone(&rx);
            let done = done.clone();
            std::thread::Builder::new()
                .name(format!("eval-{i}"))
                .spawn(move || {
                    loop {
                        let job = match rx.lock().map(|r| r.recv()) {
                            Ok(Ok(job)) => job,
                            _ => return,
                        };
                        let lease = &job.lease;
                        if lease.revoked.load(Ordering::Acquire) {
                            continue;
                        }
                        let t = Instant::now();
                        let outcome = proto::genome_from_wire(
                            &job.genome,
                            job.method,
                            &GenomeLimits::default(),
                        )
                        .map_err(|e| e.to_string())
                        .and_then(|g| {
                            evaluate(&g, job.domain, job.method, job.profile, false)
                                .map_err(|e| e.to_string())
                        })
                        .map(|e| proto::evaluation_to_wire(&e));
                        let micros = t.elapsed().as_micros() as u64;
                        if let Some(slot) = lease
                            .results
                            .lock()
                            .unwrap_or_else(PoisonError::into_inner)
                            .get_mut(job.index)
                        {
                            *slot = Some(outcome);
                        }
                        lease.micros.fetch_add(micros, Ordering::Relaxed);
                        // AcqRel: the thread that finishes the lease sees
                        // every other thread's result and time.
                        if lease.left.fetch_sub(1, Ordering::AcqRel) == 1
                            && done.send(Arc::clone(lease)).is_err()
                        {
                            return;
                        }
                    }
                })
                .expect("spawn an evaluation thread");
        }
        Pool { jobs: tx }
    }
}

struct LeaseWork {
    attempt: u32,
    run: u64,
    generation: u32,
    pool: Arc<PoolLease>,
}

/// A session's leases. When the session ends they are revoked: the master
/// requeues a lost worker's leases, and this worker never sends a result
/// of an earlier session, so their queued genomes are skipped rather than
/// evaluated for nothing while it reconnects.
struct Held(HashMap<u64, LeaseWork>);

impl Drop for Held {
    fn drop(&mut self) {
        for work in self.0.values() {
            work.pool.revoke();
        }
    }
}

enum Ended {
    /// Shut down on request (or drained): exit.
    Stop,
    /// The stream ended or failed: reconnect.
    Lost(String),
}

fn worker_message(body: v1::worker_message::Body) -> v1::WorkerMessage {
    v1::WorkerMessage { body: Some(body) }
}

/// Runs sessions until shutdown is signalled or the master refuses the worker.
pub async fn run(
    opts: ConnectOptions,
    mut shutdown: watch::Receiver<bool>,
) -> Result<(), ConnectError> {
    if opts.slots == 0 {
        return Err(ConnectError::Options("--slots must be at least 1".into()));
    }
    // Address, CA certificate and token are checked once: a mistake in them
    // is final, while a master that cannot be reached is retried.
    let target = Target::new(&opts.url, opts.tls_ca.as_deref(), opts.token.as_deref())
        .map_err(|e| ConnectError::Options(e.to_string()))?;
    let fingerprint = tokio::task::spawn_blocking(common::fingerprint::fingerprint)
        .await
        .map_err(|e| ConnectError::Options(format!("fingerprint: {e}")))?;
    let (done_tx, mut done_rx) = mpsc::unbounded_channel();
    let pool = Pool::new(opts.slots, done_tx);
    let mut backoff = Duration::from_millis(100);
    let mut failures = 0u32;
    let mut jitter = common::rng::RunRng::new(std::process::id() as u64 ^ opts.name.len() as u64);
    loop {
        if *shutdown.borrow() {
            return Ok(());
        }
        match session(
            &opts,
            &target,
            &fingerprint,
            &pool,
            &mut done_rx,
            &mut shutdown,
        )
        .await
        {
            Ok(Ended::Stop) => return Ok(()),
            Ok(Ended::Lost(why)) => {
                tracing::warn!(reason = %why, "lost the master; reconnecting");
                failures = 0;
                backoff = Duration::from_millis(100);
            }
            Err(Refusal::Final(why)) => return Err(ConnectError::Refused(why)),
            Err(Refusal::Retry(why)) => {
                failures += 1;
                if opts.max_attempts.is_some_and(|m| failures >= m) {
                    return Err(ConnectError::Unreachable {
                        url: opts.url.clone(),
                        attempts: failures,
                        last: why,
                    });
                }
                tracing::info!(reason = %why, attempt = failures, "master not reachable; retrying");
            }
        }
        let wait = backoff.mul_f64(0.5 + jitter.uniform());
        backoff = (backoff * 2).min(Duration::from_secs(10));
        tokio::select! {
            _ = tokio::time::sleep(wait) => {}
            _ = shutdown.changed() => return Ok(()),
        }
    }
}

enum Refusal {
    Final(String),
    Retry(String),
}

async fn session(
    opts: &ConnectOptions,
    target: &Target,
    fingerprint: &str,
    pool: &Pool,
    done_rx: &mut mpsc::UnboundedReceiver<Arc<PoolLease>>,
    shutdown: &mut watch::Receiver<bool>,
) -> Result<Ended, Refusal> {
    let ch = target
        .channel()
        .await
        .map_err(|e| Refusal::Retry(e.to_string()))?;
    // Advertise both encodings: the master decides whether to compress its
    // leases (`master serve --work-compression`); results go uncompressed.
    let mut client = v1::work_client::WorkClient::with_interceptor(ch, target.bearer())
        .max_decoding_message_size(MAX_CLIENT_MESSAGE_BYTES)
        .accept_compressed(tonic::codec::CompressionEncoding::Gzip)
        .accept_compressed(tonic::codec::CompressionEncoding::Zstd);
    let (out_tx, out_rx) = mpsc::channel::<v1::WorkerMessage>(64);
    let hello = v1::Hello {
        protocol_version: PROTOCOL_VERSION,
        fingerprint: fingerprint.to_string(),
        slots: opts.slots as u32,
        name: opts.name.clone(),
        code_version: env!("CARGO_PKG_VERSION").to_string(),
    };
    out_tx
        .send(worker_message(v1::worker_message::Body::Hello(hello)))
        .await
        .map_err(|e| Refusal::Retry(e.to_string()))?;
    let req = Request::new(ReceiverStream::new(out_rx));
    let mut inbound = match client.session(req).await {
        Ok(r) => r.into_inner(),
        Err(s) => return Err(classify(s)),
    };
    let welcome = match inbound.next().await {
        Some(Ok(v1::MasterMessage {
            body: Some(v1::master_message::Body::Welcome(w)),
        })) => w,
        Some(Ok(_)) => {
            return Err(Refusal::Retry(
                "the master did not start with Welcome".into(),
            ));
        }
        Some(Err(s)) => return Err(classify(s)),
        None => {
            return Err(Refusal::Retry(
                "the master closed the stream before Welcome".into(),
            ));
        }
    };
    tracing::info!(worker_id = %welcome.worker_id, url = %opts.url, "connected");
    let mut heartbeat = tokio::time::interval(Duration::from_millis(
        welcome.heartbeat_ms.clamp(100, 60_000) as u64,
    ));
    let mut held = Held(HashMap::new());
    let leases = &mut held.0;
    let flip: Option<u64> = std::env::var(FAULT_FLIP_FITNESS_ENV)
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n > 0);
    if let Some(n) = flip {
        tracing::warn!(
            every = n,
            "fault injection: flipping the last fitness bit of every {n}-th evaluation sent"
        );
    }
    // Draining: take no new leases, finish the live ones. A drain asked by
    // the master (it is shutting down) ends the session and reconnects; one
    // asked by this process (SIGTERM) ends the worker.
    let mut draining = false;
    let mut stopping = false;
    loop {
        if draining && leases.is_empty() {
            return Ok(if stopping {
                Ended::Stop
            } else {
                Ended::Lost("the master drained this worker".into())
            });
        }
        tokio::select! {
            msg = inbound.next() => match msg {
                Some(Ok(m)) => match m.body {
                    Some(v1::master_message::Body::Assign(a)) => {
                        if draining {
                            continue;
                        }
                        match accept(a, pool, leases) {
                            Ok(Some(answer)) => {
                                if out_tx.send(answer).await.is_err() {
                                    return Ok(Ended::Lost("the stream to the master closed".into()));
                                }
                            }
                            Ok(None) => {}
                            Err(why) => return Ok(Ended::Lost(why)),
                        }
                    }
                    Some(v1::master_message::Body::Revoke(r)) => {
                        if let Some(work) = leases.remove(&r.lease_id) {
                            work.pool.revoke();
                        }
                    }
                    Some(v1::master_message::Body::Drain(d)) => {
                        tracing::info!(reason = %d.reason, "master asked to drain");
                        draining = true;
                    }
                    _ => {}
                },
                Some(Err(s)) => {
                    return match classify(s) {
                        Refusal::Final(why) => Err(Refusal::Final(why)),
                        Refusal::Retry(why) => Ok(Ended::Lost(why)),
                    };
                }
                None => return Ok(Ended::Lost("the master closed the stream".into())),
            },
            Some(finished) = done_rx.recv() => {
                let Some(work) = take_finished(leases, &finished) else {
                    continue;
                };
                let lease = finished.id;
                let body = match answer(&finished) {
                    Err(reason) => v1::worker_message::Body::Reject(v1::Reject { lease_id: lease, attempt: work.attempt, reason }),
                    Ok(mut evaluations) => {
                        fault(flip, &work, lease, &mut evaluations);
                        v1::worker_message::Body::Result(v1::Result {
                            lease_id: lease,
                            attempt: work.attempt,
                            evaluations,
                            busy_micros: finished.micros.load(Ordering::Acquire),
                        })
                    }
                };
                if out_tx.send(worker_message(body)).await.is_err() {
                    return Ok(Ended::Lost("the stream to the master closed".into()));
                }
            }
            _ = heartbeat.tick() => {
                let hb = v1::Heartbeat { lease_ids: leases.keys().copied().collect() };
                if out_tx.send(worker_message(v1::worker_message::Body::Heartbeat(hb))).await.is_err() {
                    return Ok(Ended::Lost("the stream to the master closed".into()));
                }
            }
            _ = shutdown.changed(), if !stopping => {
                tracing::info!(live_leases = leases.len(), "shutting down: finishing live leases");
                draining = true;
                stopping = true;
            }
        }
    }
}

/// Takes a finished lease out of the session's table. None for a lease
/// the table does not hold (one of an earlier session, or revoked), even
/// when a lease it holds has the same id.
fn take_finished(
    leases: &mut HashMap<u64, LeaseWork>,
    finished: &Arc<PoolLease>,
) -> Option<LeaseWork> {
    match leases.get(&finished.id) {
        Some(work) if Arc::ptr_eq(&work.pool, finished) => leases.remove(&finished.id),
        _ => None,
    }
}

/// A finished lease's answer: its evaluations in genome order, or the
/// first reason one of its genomes could not be evaluated.
fn answer(finished: &PoolLease) -> Result<Vec<v1::GenomeResult>, String> {
    finished
        .take_results()
        .into_iter()
        .enumerate()
        .map(|(i, r)| match r {
            Some(Ok(e)) => Ok(v1::GenomeResult {
                index: i as u32,
                evaluation: Some(e),
            }),
            Some(Err(why)) => Err(why),
            None => Err(format!("genome {i} of the lease has no result")),
        })
        .collect()
}

/// Queues an Assign's genomes; an Assign that cannot be read is answered at once with a Reject.
fn accept(
    a: v1::Assign,
    pool: &Pool,
    leases: &mut HashMap<u64, LeaseWork>,
) -> Result<Option<v1::WorkerMessage>, String> {
    let n = a.genomes.len();
    let parsed = (|| {
        Ok::<_, proto::BadEnum>((
            proto::domain_from_wire(a.domain, "Assign.domain")?,
            proto::method_from_wire(a.method, "Assign.method")?,
            proto::profile_from_wire(a.profile, "Assign.profile")?,
        ))
    })();
    let (domain, method, profile) = match parsed {
        Ok(p) => p,
        Err(e) => {
            let reject = v1::Reject {
                lease_id: a.lease_id,
                attempt: a.attempt,
                reason: e.to_string(),
            };
            return Ok(Some(worker_message(v1::worker_message::Body::Reject(
                reject,
            ))));
        }
    };
    if n == 0 {
        let empty = v1::Result {
            lease_id: a.lease_id,
            attempt: a.attempt,
            evaluations: vec![],
            busy_micros: 0,
        };
        return Ok(Some(worker_message(v1::worker_message::Body::Result(
            empty,
        ))));
    }
    let shared = Arc::new(PoolLease::new(a.lease_id, n));
    let replaced = leases.insert(
        a.lease_id,
        LeaseWork {
            attempt: a.attempt,
            run: a.run_id,
            generation: a.generation,
            pool: Arc::clone(&shared),
        },
    );
    // A master does not reuse a lease id within a session; if one did, the
    // earlier lease could never be answered, so its genomes are skipped.
    if let Some(earlier) = replaced {
        earlier.pool.revoke();
    }
    for (index, genome) in a.genomes.into_iter().enumerate() {
        pool.jobs
            .send(Job {
                lease: Arc::clone(&shared),
                index,
                genome,
                domain,
                method,
                profile,
            })
            .map_err(|_| "the evaluation threads stopped".to_string())?;
    }
    Ok(None)
}

fn classify(s: tonic::Status) -> Refusal {
    match s.code() {
        Code::FailedPrecondition
        | Code::Unauthenticated
        | Code::PermissionDenied
        | Code::InvalidArgument => Refusal::Final(format!("{:?}: {}", s.code(), s.message())),
        _ => Refusal::Retry(format!("{:?}: {}", s.code(), s.message())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn work(pool: &Arc<PoolLease>) -> LeaseWork {
        LeaseWork {
            attempt: 1,
            run: 1,
            generation: 0,
            pool: Arc::clone(pool),
        }
    }

    fn job(lease: &Arc<PoolLease>, index: usize) -> Job {
        Job {
            lease: Arc::clone(lease),
            index,
            genome: v1::Genome::default(),
            domain: common::Domain::DualTask,
            method: common::Method::OneModule,
            profile: common::ProfileKind::Original,
        }
    }

    /// A restarted master numbers its leases from 1 again: a lease of an
    /// earlier session that finishes under the id of a lease of the new one
    /// (the CI failure: index 37 of a one-genome lease) changes nothing, nor
    /// does a lease the session no longer holds.
    #[test]
    fn leases_of_earlier_sessions_and_others_of_the_same_id_change_nothing() {
        let held = Arc::new(PoolLease::new(7, 1));
        let mut leases = HashMap::from([(7, work(&held))]);
        let earlier = Arc::new(PoolLease::new(7, 38));
        let same_id = Arc::new(PoolLease::new(7, 1));
        let other = Arc::new(PoolLease::new(8, 1));
        for stale in [&earlier, &same_id, &other] {
            assert!(take_finished(&mut leases, stale).is_none());
        }
        assert_eq!(leases.len(), 1);
        assert!(take_finished(&mut leases, &held).is_some());
        assert!(leases.is_empty());
        assert!(take_finished(&mut leases, &held).is_none(), "taken twice");
    }

    /// A session's leases still held when it ends are revoked, so their
    /// queued genomes are not evaluated while the worker reconnects.
    #[test]
    fn a_sessions_leases_are_revoked_when_it_ends() {
        let lease = Arc::new(PoolLease::new(4, 2));
        let held = Held(HashMap::from([(4, work(&lease))]));
        assert!(!lease.revoked.load(Ordering::Acquire));
        drop(held);
        assert!(lease.revoked.load(Ordering::Acquire));
    }

    /// The async side hears once per lease, after its last genome, with
    /// every genome's answer in order; a genome that cannot be read makes
    /// the lease's answer a rejection.
    #[test]
    fn a_lease_comes_back_once_when_its_last_genome_is_done() {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let pool = Pool::new(2, tx);
        let genome = proto::genome_to_wire(&common::sample::sample_genome(
            common::Domain::DualTask,
            common::Method::OneModule,
            3,
            1,
        ));
        let (good, bad) = (
            Arc::new(PoolLease::new(1, 5)),
            Arc::new(PoolLease::new(2, 3)),
        );
        for index in 0..5 {
            let mut j = job(&good, index);
            j.genome = genome.clone();
            pool.jobs.send(j).unwrap();
        }
        for index in 0..3 {
            let mut j = job(&bad, index);
            if index != 1 {
                j.genome = genome.clone();
            }
            pool.jobs.send(j).unwrap();
        }
        let mut finished = [rx.blocking_recv().unwrap(), rx.blocking_recv().unwrap()];
        finished.sort_by_key(|l| l.id);
        assert!(Arc::ptr_eq(&finished[0], &good) && Arc::ptr_eq(&finished[1], &bad));
        drop(pool);
        assert!(rx.blocking_recv().is_none(), "one message per lease");
        let evaluations = answer(&good).expect("every genome evaluated");
        assert_eq!(evaluations.len(), 5);
        let fitness = evaluations[0].evaluation.as_ref().unwrap().fitness;
        for (i, e) in evaluations.iter().enumerate() {
            assert_eq!(e.index as usize, i);
            assert_eq!(
                e.evaluation.as_ref().unwrap().fitness.to_bits(),
                fitness.to_bits()
            );
        }
        assert!(good.micros.load(Ordering::Acquire) > 0);
        assert!(answer(&bad).is_err(), "the empty genome does not decode");
    }

    /// Jobs still queued from a session that ended, or of a lease the
    /// master revoked, are skipped, not evaluated.
    #[test]
    fn the_pool_skips_jobs_of_earlier_sessions_and_revoked_leases() {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let pool = Pool::new(1, tx);
        let stale = Arc::new(PoolLease::new(1, 1));
        drop(Held(HashMap::from([(1, work(&stale))])));
        let revoked = Arc::new(PoolLease::new(2, 1));
        revoked.revoke();
        let live = Arc::new(PoolLease::new(3, 1));
        for l in [&stale, &revoked, &live] {
            pool.jobs.send(job(l, 0)).unwrap();
        }
        let d = rx.blocking_recv().expect("the live lease answered");
        assert!(Arc::ptr_eq(&d, &live));
        assert!(answer(&d).is_err(), "an empty genome does not decode");
        drop(pool);
        assert!(
            rx.blocking_recv().is_none(),
            "the skipped jobs were never answered"
        );
        for l in [&stale, &revoked] {
            assert_eq!(l.left.load(Ordering::Acquire), 1, "not evaluated");
        }
    }
}
