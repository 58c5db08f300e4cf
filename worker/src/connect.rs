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
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc as std_mpsc};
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

/// One genome to evaluate.
struct Job {
    /// The session that queued it (see [`Pool::begin_session`]).
    session: u64,
    lease: u64,
    index: usize,
    genome: v1::Genome,
    domain: common::Domain,
    method: common::Method,
    profile: common::ProfileKind,
}

/// One finished genome.
struct Done {
    /// The session whose lease it belongs to.
    session: u64,
    lease: u64,
    index: usize,
    outcome: Result<v1::Evaluation, String>,
    micros: u64,
}

/// Evaluation threads fed from a channel; results come back to the async side.
///
/// Lease ids are a master's: one restarted from its database numbers its
/// leases from 1 again, so a genome queued in an earlier session could
/// finish under the id of a different lease of the new one, at an index it
/// may not have (a CI run saw a worker panic on "index 37, len 1") or over
/// another genome's result. Each job and result therefore carries its
/// session, a result of an earlier session is dropped, and a job of an
/// earlier session still queued is skipped unevaluated.
struct Pool {
    jobs: std_mpsc::Sender<Job>,
    session: Arc<AtomicU64>,
}

impl Pool {
    fn new(slots: usize, done: mpsc::UnboundedSender<Done>) -> Pool {
        let (tx, rx) = std_mpsc::channel::<Job>();
        let rx = Arc::new(Mutex::new(rx));
        let session = Arc::new(AtomicU64::new(0));
        for i in 0..slots {
            let rx = Arc::clone(&rx);
            let done = done.clone();
            let current = Arc::clone(&session);
            std::thread::Builder::new()
                .name(format!("eval-{i}"))
                .spawn(move || {
                    loop {
                        let job = match rx.lock().map(|r| r.recv()) {
                            Ok(Ok(job)) => job,
                            _ => return,
                        };
                        if job.session != current.load(Ordering::Acquire) {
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
                        if done
                            .send(Done {
                                session: job.session,
                                lease: job.lease,
                                index: job.index,
                                outcome,
                                micros,
                            })
                            .is_err()
                        {
                            return;
                        }
                    }
                })
                .expect("spawn an evaluation thread");
        }
        Pool { jobs: tx, session }
    }

    /// Starts a new session: from now on the jobs of earlier ones are skipped.
    fn begin_session(&self) -> u64 {
        self.session.fetch_add(1, Ordering::AcqRel) + 1
    }
}

struct LeaseWork {
    attempt: u32,
    run: u64,
    generation: u32,
    results: Vec<Option<v1::Evaluation>>,
    left: usize,
    micros: u64,
    failed: Option<String>,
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
    done_rx: &mut mpsc::UnboundedReceiver<Done>,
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
    let epoch = pool.begin_session();
    let mut heartbeat = tokio::time::interval(Duration::from_millis(
        welcome.heartbeat_ms.clamp(100, 60_000) as u64,
    ));
    let mut leases: HashMap<u64, LeaseWork> = HashMap::new();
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
                        match accept(a, pool, epoch, &mut leases) {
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
                        leases.remove(&r.lease_id);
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
            Some(d) = done_rx.recv() => {
                let lease = d.lease;
                if !record(&mut leases, epoch, d) {
                    continue;
                }
                let mut work = leases.remove(&lease).expect("present");
                let body = match work.failed.take() {
                    Some(reason) => v1::worker_message::Body::Reject(v1::Reject { lease_id: lease, attempt: work.attempt, reason }),
                    None => {
                        let mut evaluations: Vec<v1::GenomeResult> = std::mem::take(&mut work.results)
                            .into_iter()
                            .enumerate()
                            .map(|(i, e)| v1::GenomeResult { index: i as u32, evaluation: e })
                            .collect();
                        fault(flip, &work, lease, &mut evaluations);
                        v1::worker_message::Body::Result(v1::Result {
                            lease_id: lease,
                            attempt: work.attempt,
                            evaluations,
                            busy_micros: work.micros,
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

/// Records a finished genome in its lease; true when that completes the
/// lease. A result of an earlier session, of a lease no longer held
/// (revoked), or at an index the lease does not have, changes nothing.
fn record(leases: &mut HashMap<u64, LeaseWork>, session: u64, d: Done) -> bool {
    if d.session != session {
        return false;
    }
    let Some(work) = leases.get_mut(&d.lease) else {
        return false;
    };
    let Some(slot) = work.results.get_mut(d.index) else {
        return false;
    };
    if slot.is_some() {
        return false;
    }
    work.micros += d.micros;
    match d.outcome {
        Ok(e) => *slot = Some(e),
        Err(why) => work.failed = Some(why),
    }
    work.left -= 1;
    work.left == 0
}

/// Queues an Assign's genomes; an Assign that cannot be read is answered at once with a Reject.
fn accept(
    a: v1::Assign,
    pool: &Pool,
    session: u64,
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
    leases.insert(
        a.lease_id,
        LeaseWork {
            attempt: a.attempt,
            run: a.run_id,
            generation: a.generation,
            results: vec![None; n],
            left: n,
            micros: 0,
            failed: None,
        },
    );
    for (index, genome) in a.genomes.into_iter().enumerate() {
        pool.jobs
            .send(Job {
                session,
                lease: a.lease_id,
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

    fn lease_of(n: usize) -> LeaseWork {
        LeaseWork {
            attempt: 1,
            run: 1,
            generation: 0,
            results: vec![None; n],
            left: n,
            micros: 0,
            failed: None,
        }
    }

    fn done(session: u64, lease: u64, index: usize) -> Done {
        Done {
            session,
            lease,
            index,
            outcome: Ok(v1::Evaluation::default()),
            micros: 5,
        }
    }

    /// A restarted master numbers its leases from 1 again: a genome of an
    /// earlier session that finishes under a lease id of the new one (the
    /// CI failure: index 37 of a one-genome lease) changes nothing, nor
    /// does an index the lease lacks or a second result for one genome.
    #[test]
    fn results_of_earlier_sessions_and_foreign_indices_change_nothing() {
        let mut leases = HashMap::from([(7, lease_of(2))]);
        assert!(!record(&mut leases, 2, done(1, 7, 37)));
        assert!(!record(&mut leases, 2, done(1, 7, 0)));
        assert!(!record(&mut leases, 2, done(2, 7, 37)));
        assert!(!record(&mut leases, 2, done(2, 8, 0)));
        let w = &leases[&7];
        assert_eq!((w.left, w.micros), (2, 0));
        assert!(w.results.iter().all(Option::is_none));
        assert!(!record(&mut leases, 2, done(2, 7, 1)));
        assert!(!record(&mut leases, 2, done(2, 7, 1)), "a second result");
        assert_eq!(leases[&7].left, 1);
        assert!(
            record(&mut leases, 2, done(2, 7, 0)),
            "the lease is complete"
        );
    }

    /// A job queued by an earlier session is skipped, not evaluated.
    #[test]
    fn the_pool_skips_jobs_of_earlier_sessions() {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let pool = Pool::new(1, tx);
        let old = pool.begin_session();
        let new = pool.begin_session();
        for (session, lease) in [(old, 1), (new, 2)] {
            pool.jobs
                .send(Job {
                    session,
                    lease,
                    index: 0,
                    genome: v1::Genome::default(),
                    domain: common::Domain::DualTask,
                    method: common::Method::OneModule,
                    profile: common::ProfileKind::Original,
                })
                .unwrap();
        }
        let d = rx.blocking_recv().expect("the new session's job answered");
        assert_eq!((d.session, d.lease), (new, 2));
        assert!(d.outcome.is_err(), "an empty genome does not decode");
        drop(pool);
        assert!(
            rx.blocking_recv().is_none(),
            "the old job was never answered"
        );
    }
}
