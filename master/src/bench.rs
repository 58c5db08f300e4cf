//! `master bench-master`: the master's own cost per evaluation, driven by a bench-only client.
//!
//! Starts `master serve` (this executable) on a scratch database and a free
//! loopback port, submits a built-in dual-task experiment, and connects
//! sessions of [`instant_session`], a **bench-only client** that answers every
//! lease at once with a synthetic fitness (a hash of the genome) instead of
//! evaluating it. The master does all its real work: leasing, encoding
//! genomes, checking results, speciation, reproduction, checkpoints. The
//! figures are the evaluations/s it sustains and its CPU time per evaluation
//! (from `/proc`), set against a real dual-task evaluation's CPU time. It
//! never connects to a user's master and deletes its scratch files.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use proto::{PROTOCOL_VERSION, encoded, v1};
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

/// What `bench-master` is asked to do.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Bench sessions.
    pub connections: usize,
    /// Slots each session announces.
    pub slots: u32,
    /// Measured seconds, after the warm-up.
    pub seconds: f64,
    /// Simulated evaluation time per genome per slot, ms (0: answer at once).
    pub eval_ms: f64,
    /// An experiment TOML to drive instead of the built-in one.
    pub experiment: Option<String>,
    /// After the window, SIGKILL the master and time a restart on its
    /// database until the first lease.
    pub restart: bool,
    /// `master serve --snapshot-generations` for the bench master (serve's
    /// default when None).
    pub snapshot_generations: Option<u32>,
    /// `master serve --snapshot-seconds` (serve's default when None).
    pub snapshot_seconds: Option<f64>,
}

/// What `bench-master` measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MasterBench {
    /// Bench sessions.
    pub connections: usize,
    /// Slots each session announced.
    pub slots: u32,
    /// Simulated evaluation time, ms (0: instant answers).
    pub eval_ms: f64,
    /// Runs of the experiment driven.
    pub runs: usize,
    /// The snapshot policy the bench master ran with, when not serve's
    /// default: generations, seconds.
    pub snapshot_generations: Option<u32>,
    /// See `snapshot_generations`.
    pub snapshot_seconds: Option<f64>,
    /// Length of the measured window.
    pub seconds: f64,
    /// Evaluations answered in the window.
    pub evaluations: u64,
    /// Evaluations per second the master sustained.
    pub evaluations_per_second: f64,
    /// The master process's CPU seconds (user + system) in the window.
    pub master_cpu_seconds: f64,
    /// Master CPU per evaluation, microseconds.
    pub master_cpu_micros_per_evaluation: f64,
    /// The master's resident memory at the end of the window, MiB.
    pub master_rss_mib: f64,
    /// Its peak resident memory, MiB.
    pub master_peak_rss_mib: f64,
    /// Share of the simulated slots' time spent evaluating, that is not
    /// waiting for work (eval_ms > 0).
    pub slot_utilisation: Option<f64>,
    /// Evaluations x eval_ms over slot time: below `slot_utilisation` when
    /// the simulation's timers fire late (a busy machine), not the master.
    pub nominal_utilisation: Option<f64>,
    /// Lease round trip (issue to result, as the master saw it), p50 and p99, ms.
    pub lease_rtt_ms: Option<(f64, f64)>,
    /// Share of generations (since the master started) whose apply began
    /// while another run's was in progress: reproduction on several cores.
    pub concurrent_applies: Option<f64>,
    /// Seconds from starting a master on the killed one's database to the
    /// first lease a session received (with --restart).
    pub restart_to_first_lease_seconds: Option<f64>,
    /// One dual-task 1M evaluation's CPU time on a worker, microseconds.
    pub dual_task_evaluation_micros: f64,
    /// The master's CPU per evaluation as a share of one dual-task evaluation.
    pub master_share_of_evaluation: f64,
}

/// The built-in experiment: long enough never to finish during a bench.
const EXPERIMENT: &str = r#"
name = "bench-master"
seed = 1
domains = ["dual_task"]
methods = ["1M", "3M"]
runs = 8
generations = 100000
population = 300
"#;

/// CPU seconds (user + system, all threads) of a process, from `/proc/PID/stat`.
fn process_cpu_seconds(pid: u32) -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .with_context(|| format!("cannot read /proc/{pid}/stat"))?;
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| -> anyhow::Result<f64> {
        Ok(f.get(i).context("short /proc stat")?.parse::<u64>()? as f64)
    };
    // utime and stime are fields 14 and 15 (1-based), 11 and 12 here; in
    // USER_HZ ticks, which Linux fixes at 100 for every userspace interface.
    Ok((ticks(11)? + ticks(12)?) / 100.0)
}

/// FNV-1a over bytes: the synthetic fitness's hash.
fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A synthetic fitness in [1e-7, 1) from the genome's wire bytes, as the
/// master encoded them (read uncopied: the client costs the machine little).
fn synthetic(genome: &[u8]) -> encoded::Evaluation {
    encoded::Evaluation {
        fitness: 1e-7 + (fnv(genome) % 1_000_000) as f64 / 1e6,
        ..Default::default()
    }
}

/// What bench sessions count, shared.
#[derive(Default)]
struct Tally {
    /// Evaluations answered.
    answered: AtomicU64,
    /// Simulated slot time spent evaluating, ns.
    busy_nanos: AtomicU64,
    /// When the first Assign arrived, ns after `epoch`.
    first_assign_nanos: AtomicU64,
}

/// One lease being worked through by a session's simulated slots.
struct Pending {
    lease_id: u64,
    attempt: u32,
    left: std::sync::atomic::AtomicUsize,
    results: std::sync::Mutex<Vec<Option<encoded::GenomeResult>>>,
}

/// The bench-only client: one Work session that answers each Assign with
/// synthetic evaluations (fitness from the genome's hash), either at once
/// or, with `eval > 0`, after `eval` per genome on each of `slots`
/// simulated slots (a timer, no computation: a simulated cluster).
/// Never point it at a real experiment.
async fn bench_session(
    addr: String,
    fingerprint: String,
    slots: u32,
    eval: Duration,
    tally: Arc<Tally>,
    epoch: Instant,
) -> anyhow::Result<()> {
    // The workers' own endpoint (frame size, keepalives), so the master
    // serves the bench's sessions as it serves `worker connect`.
    let channel = proto::transport::Target::new(&addr, None, None)?
        .channel()
        .await?;
    let mut client = proto::encoded::work_client::WorkClient::new(channel)
        .max_decoding_message_size(proto::transport::MAX_CLIENT_MESSAGE_BYTES);
    let (tx, rx) = tokio::sync::mpsc::channel::<encoded::WorkerMessage>(1024);
    tx.send(encoded::WorkerMessage {
        body: Some(encoded::WorkerBody::Hello(v1::Hello {
            protocol_version: PROTOCOL_VERSION,
            fingerprint,
            slots,
            name: "bench-only-client".into(),
            code_version: env!("CARGO_PKG_VERSION").into(),
        })),
    })
    .await?;
    let mut inbound = client.session(ReceiverStream::new(rx)).await?.into_inner();
    // The simulated slots: each takes the next genome, "evaluates" it for
    // `eval`, and the slot that finishes a lease's last genome sends its Result.
    let (work, queue) = tokio::sync::mpsc::unbounded_channel::<(Arc<Pending>, usize)>();
    let queue = Arc::new(tokio::sync::Mutex::new(queue));
    let mut slot_tasks = Vec::new();
    if !eval.is_zero() {
        for _ in 0..slots {
            let (queue, tx, tally) = (queue.clone(), tx.clone(), tally.clone());
            slot_tasks.push(tokio::spawn(async move {
                loop {
                    let Some((lease, i)) = queue.lock().await.recv().await else {
                        return;
                    };
                    let t = Instant::now();
                    tokio::time::sleep(eval).await;
                    tally
                        .busy_nanos
                        .fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
                    if lease.left.fetch_sub(1, Ordering::AcqRel) == 1 {
                        let evaluations: Vec<_> =
                            std::mem::take(&mut *lease.results.lock().expect("results"))
                                .into_iter()
                                .flatten()
                                .collect();
                        tally
                            .answered
                            .fetch_add(evaluations.len() as u64, Ordering::Relaxed);
                        let r = encoded::WorkerResult {
                            lease_id: lease.lease_id,
                            attempt: lease.attempt,
                            evaluations,
                            busy_micros: (eval.as_micros() as u64).max(1),
                        };
                        let m = encoded::WorkerMessage {
                            body: Some(encoded::WorkerBody::Result(r)),
                        };
                        if tx.send(m).await.is_err() {
                            return;
                        }
                    }
                    let _ = i;
                }
            }));
        }
    }
    let mut heartbeat = tokio::time::interval(Duration::from_millis(500));
    let outcome = loop {
        tokio::select! {
            m = inbound.next() => {
                let Some(m) = m else { break Ok(()) };
                let m = match m { Ok(m) => m, Err(e) => break Err(e.into()) };
                let Some(proto::encoded::Body::Assign(a)) = m.body else { continue };
                let _ = tally.first_assign_nanos.compare_exchange(
                    0,
                    epoch.elapsed().as_nanos() as u64,
                    Ordering::Relaxed,
                    Ordering::Relaxed,
                );
                let evaluations: Vec<_> = a
                    .genomes
                    .iter()
                    .enumerate()
                    .map(|(i, g)| encoded::GenomeResult { index: i as u32, evaluation: Some(synthetic(g)) })
                    .collect();
                if eval.is_zero() {
                    tally.answered.fetch_add(evaluations.len() as u64, Ordering::Relaxed);
                    let r = encoded::WorkerResult { lease_id: a.lease_id, attempt: a.attempt, evaluations, busy_micros: 1 };
                    if tx.send(encoded::WorkerMessage { body: Some(encoded::WorkerBody::Result(r)) }).await.is_err() {
                        break Ok(());
                    }
                    continue;
                }
                let n = evaluations.len();
                let lease = Arc::new(Pending {
                    lease_id: a.lease_id,
                    attempt: a.attempt,
                    left: n.into(),
                    results: std::sync::Mutex::new(evaluations.into_iter().map(Some).collect()),
                });
                for i in 0..n {
                    let _ = work.send((lease.clone(), i));
                }
            }
            _ = heartbeat.tick() => {
                let hb = v1::Heartbeat { lease_ids: vec![] };
                if tx.send(encoded::WorkerMessage { body: Some(encoded::WorkerBody::Heartbeat(hb)) }).await.is_err() {
                    break Ok(());
                }
            }
        }
    };
    for t in slot_tasks {
        t.abort();
    }
    outcome
}

/// The resident and peak resident memory of a process, MiB, from `/proc/PID/status`.
fn process_rss_mib(pid: u32) -> anyhow::Result<(f64, f64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .with_context(|| format!("cannot read /proc/{pid}/status"))?;
    let field = |name: &str| -> anyhow::Result<f64> {
        let line = status
            .lines()
            .find(|l| l.starts_with(name))
            .with_context(|| format!("no {name} in /proc/{pid}/status"))?;
        let kib: f64 = line
            .split_whitespace()
            .nth(1)
            .context("short /proc status line")?
            .parse()?;
        Ok(kib / 1024.0)
    };
    Ok((field("VmRSS:")?, field("VmHWM:")?))
}

/// The master's Prometheus text.
async fn scrape(metrics: &str) -> Option<String> {
    tokio::task::spawn_blocking({
        let metrics = metrics.to_string();
        move || {
            use std::io::{Read, Write};
            let mut s = std::net::TcpStream::connect(&metrics).ok()?;
            s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
            write!(s, "GET /metrics HTTP/1.0\r\nHost: {metrics}\r\n\r\n").ok()?;
            let mut out = String::new();
            s.read_to_string(&mut out).ok()?;
            Some(out)
        }
    })
    .await
    .ok()?
}

/// A metric's value in Prometheus text, by its full key (name and labels).
fn metric(text: &str, key: &str) -> Option<f64> {
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.trim().parse::<f64>().ok())
}

/// Quantiles 0.5 and 0.99 of the master's lease round-trip summary, ms.
fn lease_rtt(text: &str) -> Option<(f64, f64)> {
    let q = |quantile: &str| {
        metric(
            text,
            &format!("mbh_lease_rtt_seconds{{quantile=\"{quantile}\"}}"),
        )
        .map(|v| v * 1e3)
    };
    Some((q("0.5")?, q("0.99")?))
}

/// Kills the child master and removes the scratch directory on every exit path.
struct Scratch {
    child: std::process::Child,
    dir: PathBuf,
}

impl Drop for Scratch {
    fn drop(&mut self) {
        // SIGTERM first: the master drains (and a profiler wrapped around it,
        // such as callgrind, writes its output); SIGKILL if it takes too long.
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline && matches!(self.child.try_wait(), Ok(None)) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A free loopback port.
fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// Starts `master serve` on the scratch database, logging to `log`.
fn serve(
    exe: &Path,
    o: &BenchOptions,
    dir: &Path,
    port: u16,
    metrics: &str,
    log: &str,
) -> anyhow::Result<std::process::Child> {
    let log = std::fs::File::create(dir.join(log))?;
    let mut policy = Vec::new();
    if let Some(k) = o.snapshot_generations {
        policy.extend(["--snapshot-generations".to_string(), k.to_string()]);
    }
    if let Some(t) = o.snapshot_seconds {
        policy.extend(["--snapshot-seconds".to_string(), t.to_string()]);
    }
    std::process::Command::new(exe)
        .args([
            "serve",
            "--listen",
            &format!("127.0.0.1:{port}"),
            "--metrics",
            metrics,
            "--db",
        ])
        .arg(dir.join("bench.sqlite"))
        .args(policy)
        .env("RUST_LOG", "warn")
        .stdin(std::process::Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("cannot start {}", exe.display()))
}

/// Connects a Control client, waiting up to `wait` for the master to listen.
async fn control(
    addr: &str,
    wait: Duration,
) -> anyhow::Result<v1::control_client::ControlClient<tonic::transport::Channel>> {
    let ready = Instant::now();
    loop {
        match v1::control_client::ControlClient::connect(addr.to_string()).await {
            Ok(c) => return Ok(c),
            Err(_) if ready.elapsed() < wait => tokio::time::sleep(Duration::from_millis(20)).await,
            Err(e) => bail!("the bench master did not start: {e}"),
        }
    }
}

/// Runs the benchmark described by `o`.
pub async fn run(exe: &Path, o: &BenchOptions) -> anyhow::Result<MasterBench> {
    if o.connections == 0 || o.slots == 0 || !o.seconds.is_finite() || o.seconds <= 0.0 {
        bail!("--connections, --slots and --seconds must be positive");
    }
    if !o.eval_ms.is_finite() || o.eval_ms < 0.0 {
        bail!("--eval-ms must be a number of milliseconds, 0 or more");
    }
    if o.snapshot_generations == Some(0) {
        bail!("--snapshot-generations must be at least 1");
    }
    if o.snapshot_seconds
        .is_some_and(|t| !t.is_finite() || t < 0.0)
    {
        bail!("--snapshot-seconds must be a number of seconds, 0 or more");
    }
    let toml = o
        .experiment
        .clone()
        .unwrap_or_else(|| EXPERIMENT.to_string());
    let spec = crate::experiment::ExperimentSpec::parse(&toml)?;
    let runs = spec.plan()?.len();
    let dir = std::env::temp_dir().join(format!("mbh-bench-master-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let port = free_port()?;
    let metrics = format!("127.0.0.1:{}", free_port()?);
    let child = serve(exe, o, &dir, port, &metrics, "master.log")?;
    let mut scratch = Scratch { child, dir };
    let addr = format!("http://127.0.0.1:{port}");
    control(&addr, Duration::from_secs(30))
        .await?
        .create_experiment(v1::CreateExperimentRequest {
            toml,
            dry_run: false,
        })
        .await
        .map_err(|s| anyhow::anyhow!("creating the bench experiment: {}", s.message()))?;

    // A real evaluation's CPU time, to set the master's cost against.
    let eval = tokio::task::spawn_blocking(|| {
        worker::bench::bench(
            common::Domain::DualTask,
            common::Method::OneModule,
            common::ProfileKind::Corrected,
            200,
            1,
        )
    })
    .await?;
    let fingerprint = tokio::task::spawn_blocking(common::fingerprint::fingerprint).await?;

    let eval_time = Duration::from_secs_f64(o.eval_ms / 1e3);
    let start_sessions = |tally: &Arc<Tally>, epoch: Instant| -> Vec<_> {
        (0..o.connections)
            .map(|_| {
                tokio::spawn(bench_session(
                    addr.clone(),
                    fingerprint.clone(),
                    o.slots,
                    eval_time,
                    tally.clone(),
                    epoch,
                ))
            })
            .collect()
    };
    let tally = Arc::new(Tally::default());
    let sessions = start_sessions(&tally, Instant::now());
    // Warm-up: connections, the first generations, the batch sizes settle.
    tokio::time::sleep(Duration::from_secs(if o.eval_ms > 0.0 { 5 } else { 2 })).await;
    let pid = scratch.child.id();
    let (e0, b0, c0, t0) = (
        tally.answered.load(Ordering::Relaxed),
        tally.busy_nanos.load(Ordering::Relaxed),
        process_cpu_seconds(pid)?,
        Instant::now(),
    );
    tokio::time::sleep(Duration::from_secs_f64(o.seconds)).await;
    let (e1, b1, c1, secs) = (
        tally.answered.load(Ordering::Relaxed),
        tally.busy_nanos.load(Ordering::Relaxed),
        process_cpu_seconds(pid)?,
        t0.elapsed().as_secs_f64(),
    );
    let (rss, peak) = process_rss_mib(pid)?;
    let text = scrape(&metrics).await.unwrap_or_default();
    let rtt = lease_rtt(&text);
    let concurrent_applies = metric(&text, "mbh_applies_concurrent_total")
        .zip(metric(&text, "mbh_applies_total"))
        .filter(|&(_, all)| all > 0.0)
        .map(|(c, all)| c / all);
    for s in &sessions {
        if s.is_finished() {
            bail!("a bench session ended early (see the master log)");
        }
        s.abort();
    }
    let restart = if o.restart {
        // The worst restart: SIGKILL, so every run replays its log.
        let _ = scratch.child.kill();
        let _ = scratch.child.wait();
        let started = Instant::now();
        scratch.child = serve(exe, o, &scratch.dir, port, &metrics, "master-restart.log")?;
        // It listens once every run is rebuilt; sessions connect then.
        control(&addr, Duration::from_secs(600)).await?;
        let tally = Arc::new(Tally::default());
        let sessions = start_sessions(&tally, started);
        let end = started + Duration::from_secs(600);
        while tally.first_assign_nanos.load(Ordering::Relaxed) == 0 {
            if Instant::now() > end {
                bail!("no lease within 600 s of the restart");
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        for s in &sessions {
            s.abort();
        }
        Some(tally.first_assign_nanos.load(Ordering::Relaxed) as f64 / 1e9)
    } else {
        None
    };
    drop(scratch);
    let evaluations = e1 - e0;
    if evaluations == 0 {
        bail!("the master answered no evaluations in {secs:.1} s");
    }
    let cpu = c1 - c0;
    let per_eval = cpu * 1e6 / evaluations as f64;
    let eval_micros = 1e6 / eval.evaluations_per_second;
    let slot_seconds = secs * o.connections as f64 * o.slots as f64;
    Ok(MasterBench {
        connections: o.connections,
        slots: o.slots,
        eval_ms: o.eval_ms,
        runs,
        snapshot_generations: o.snapshot_generations,
        snapshot_seconds: o.snapshot_seconds,
        seconds: secs,
        evaluations,
        evaluations_per_second: evaluations as f64 / secs,
        master_cpu_seconds: cpu,
        master_cpu_micros_per_evaluation: per_eval,
        master_rss_mib: rss,
        master_peak_rss_mib: peak,
        slot_utilisation: (o.eval_ms > 0.0).then(|| (b1 - b0) as f64 / 1e9 / slot_seconds),
        nominal_utilisation: (o.eval_ms > 0.0)
            .then(|| evaluations as f64 * o.eval_ms / 1e3 / slot_seconds),
        lease_rtt_ms: rtt,
        concurrent_applies,
        restart_to_first_lease_seconds: restart,
        dual_task_evaluation_micros: eval_micros,
        master_share_of_evaluation: per_eval / eval_micros,
    })
}
