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
use prost::Message;
use proto::{PROTOCOL_VERSION, v1};
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

/// What `bench-master` measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MasterBench {
    /// Instant-answer sessions.
    pub connections: usize,
    /// Slots each session announced.
    pub slots: u32,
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

/// The bench-only client: one Work session that answers each Assign at
/// once with synthetic evaluations (fitness in [1e-7, 1) from the genome's
/// hash) and counts them into `answered`. Never point it at a real experiment.
async fn instant_session(
    addr: String,
    fingerprint: String,
    slots: u32,
    answered: Arc<AtomicU64>,
) -> anyhow::Result<()> {
    let mut client = v1::work_client::WorkClient::connect(addr)
        .await?
        .max_decoding_message_size(64 << 20);
    let (tx, rx) = tokio::sync::mpsc::channel::<v1::WorkerMessage>(256);
    tx.send(v1::WorkerMessage {
        body: Some(v1::worker_message::Body::Hello(v1::Hello {
            protocol_version: PROTOCOL_VERSION,
            fingerprint,
            slots,
            name: "bench-only-instant-client".into(),
            code_version: env!("CARGO_PKG_VERSION").into(),
        })),
    })
    .await?;
    let mut inbound = client.session(ReceiverStream::new(rx)).await?.into_inner();
    let mut heartbeat = tokio::time::interval(Duration::from_millis(500));
    loop {
        tokio::select! {
            m = inbound.next() => {
                let Some(m) = m else { return Ok(()) };
                if let Some(v1::master_message::Body::Assign(a)) = m?.body {
                    let evaluations = a
                        .genomes
                        .iter()
                        .enumerate()
                        .map(|(i, g)| v1::GenomeResult {
                            index: i as u32,
                            evaluation: Some(v1::Evaluation {
                                fitness: 1e-7 + (fnv(&g.encode_to_vec()) % 1_000_000) as f64 / 1e6,
                                per_env: vec![],
                                brain_steps: vec![],
                                collisions: 0,
                                robot_steps: 0,
                            }),
                        })
                        .collect::<Vec<_>>();
                    answered.fetch_add(evaluations.len() as u64, Ordering::Relaxed);
                    let r = v1::Result { lease_id: a.lease_id, attempt: a.attempt, evaluations, busy_micros: 1 };
                    tx.send(v1::WorkerMessage { body: Some(v1::worker_message::Body::Result(r)) }).await?;
                }
            }
            _ = heartbeat.tick() => {
                let hb = v1::Heartbeat { lease_ids: vec![] };
                tx.send(v1::WorkerMessage { body: Some(v1::worker_message::Body::Heartbeat(hb)) }).await?;
            }
        }
    }
}

/// Kills the child master and removes the scratch directory on every exit path.
struct Scratch {
    child: std::process::Child,
    dir: PathBuf,
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Runs the benchmark: `connections` instant sessions of `slots` slots for
/// `seconds` after a warm-up.
pub async fn run(
    exe: &Path,
    connections: usize,
    slots: u32,
    seconds: f64,
) -> anyhow::Result<MasterBench> {
    if connections == 0 || slots == 0 || !seconds.is_finite() || seconds <= 0.0 {
        bail!("--connections, --slots and --seconds must be positive");
    }
    let dir = std::env::temp_dir().join(format!("mbh-bench-master-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let log = std::fs::File::create(dir.join("master.log"))?;
    let child = std::process::Command::new(exe)
        .args(["serve", "--listen", &format!("127.0.0.1:{port}"), "--db"])
        .arg(dir.join("bench.sqlite"))
        .env("RUST_LOG", "warn")
        .stdin(std::process::Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("cannot start {}", exe.display()))?;
    let scratch = Scratch { child, dir };
    let addr = format!("http://127.0.0.1:{port}");
    let ready = Instant::now();
    let mut control = loop {
        match v1::control_client::ControlClient::connect(addr.clone()).await {
            Ok(c) => break c,
            Err(_) if ready.elapsed() < Duration::from_secs(30) => {
                tokio::time::sleep(Duration::from_millis(100)).await
            }
            Err(e) => bail!("the bench master did not start: {e}"),
        }
    };
    control
        .create_experiment(v1::CreateExperimentRequest {
            toml: EXPERIMENT.into(),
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

    let answered = Arc::new(AtomicU64::new(0));
    let sessions: Vec<_> = (0..connections)
        .map(|_| {
            tokio::spawn(instant_session(
                addr.clone(),
                fingerprint.clone(),
                slots,
                answered.clone(),
            ))
        })
        .collect();
    // Warm-up: connections, the first generations, the batch sizes settle.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let pid = scratch.child.id();
    let (e0, c0, t0) = (
        answered.load(Ordering::Relaxed),
        process_cpu_seconds(pid)?,
        Instant::now(),
    );
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let (e1, c1, secs) = (
        answered.load(Ordering::Relaxed),
        process_cpu_seconds(pid)?,
        t0.elapsed().as_secs_f64(),
    );
    for s in &sessions {
        if s.is_finished() {
            bail!("a bench session ended early (see the master log)");
        }
        s.abort();
    }
    drop(scratch);
    let evaluations = e1 - e0;
    if evaluations == 0 {
        bail!("the master answered no evaluations in {secs:.1} s");
    }
    let cpu = c1 - c0;
    let per_eval = cpu * 1e6 / evaluations as f64;
    let eval_micros = 1e6 / eval.evaluations_per_second;
    Ok(MasterBench {
        connections,
        slots,
        seconds: secs,
        evaluations,
        evaluations_per_second: evaluations as f64 / secs,
        master_cpu_seconds: cpu,
        master_cpu_micros_per_evaluation: per_eval,
        dual_task_evaluation_micros: eval_micros,
        master_share_of_evaluation: per_eval / eval_micros,
    })
}
