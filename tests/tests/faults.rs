//! Fault injection with real processes. Each test disturbs a served run
//! and asserts that its final history (every generation's champion fitness
//! bits and genome) equals the undisturbed standalone run's:
//! - workers SIGKILLed and restarted at seeded random points, 24 times;
//! - the master SIGKILLed and restarted 6 times, once inside a step's
//!   transaction (the `MBH_FAULT_CHECKPOINT_DELAY_MS` hook holds it open);
//! - the master SIGKILLed right after a snapshot, just before the next one
//!   (so a restart replays the most logged steps) and inside a snapshot's
//!   transaction (`MBH_FAULT_SNAPSHOT_DELAY_MS`);
//! - a worker SIGSTOPped past its lease deadline, then SIGCONTed: its stale
//!   results are ignored and counted (`mbh_stale_results_total`);
//! - workers joining and leaving (SIGTERM) during the run.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use e2e::*;

/// The schedule's generator: splitmix64, so the schedule is fixed by the seed.
struct Schedule(u64);

impl Schedule {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce5_e9b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A delay in [lo, hi) ms.
    fn millis(&mut self, lo: u64, hi: u64) -> Duration {
        Duration::from_millis(lo + self.next() % (hi - lo))
    }
}

/// One run of the dual task, long enough to be disturbed many times.
fn experiment(dir: &TempDir, name: &str, population: u32, generations: u32) -> PathBuf {
    experiment_at(
        dir.join(&format!("{name}.toml")),
        name,
        population,
        generations,
    )
}

/// [`experiment`] written to the file `p`.
fn experiment_at(p: PathBuf, name: &str, population: u32, generations: u32) -> PathBuf {
    std::fs::write(
        &p,
        format!(
            "name = \"{name}\"\nseed = 23\ndomains = [\"dual_task\"]\nmethods = [\"2M\"]\nruns = 1\n\
             generations = {generations}\npopulation = {population}\n"
        ),
    )
    .unwrap();
    p
}

fn submit(port: u16, toml: &Path) {
    let addr = format!("http://127.0.0.1:{port}");
    let o = run(
        "master",
        &["submit", toml.to_str().unwrap(), "--addr", &addr],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn done(db: &Path) -> bool {
    runs_done(db) == (1, 1)
}

fn wait_done(db: &Path, timeout: Duration) {
    wait_until(timeout, "the run to finish", || done(db));
}

/// Starts a master whose write hook `hook` holds each `what` transaction
/// open for 3 s after its rows are written, and SIGKILLs it 0.5 s into
/// the first one.
fn kill_inside_a_write(
    dir: &TempDir,
    port: u16,
    db: &Path,
    extra: &[&str],
    hook: &str,
    what: &str,
) {
    let log = dir.join(&format!("master-{what}-hook.log"));
    let listen = format!("127.0.0.1:{port}");
    let mut args = vec!["serve", "--listen", &listen, "--db", db.to_str().unwrap()];
    args.extend_from_slice(extra);
    let mut hooked = Proc::start_env("master", &args, &log, &[(hook, "3000")]);
    // The checkpoint hook delays every transaction, and the first one after
    // a restart may be a snapshot (logged as such) when the run's log is
    // due one: its kill must land inside whichever comes first. (A CI run
    // waited for the second one, and the first committed a generation.)
    let needle = if hook == "MBH_FAULT_CHECKPOINT_DELAY_MS" {
        "fault injection: ".to_string()
    } else {
        format!("fault injection: {what} transaction open")
    };
    let end = Instant::now() + Duration::from_secs(120);
    while !std::fs::read_to_string(&log)
        .unwrap_or_default()
        .contains(&needle)
    {
        assert!(Instant::now() < end, "no {what} write began");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    hooked.kill();
}

/// Kills after which the 24-kill test lets the run go on undisturbed for
/// this many generations before it stops the served run.
const GENERATIONS_AFTER_THE_LAST_KILL: u32 = 5;

#[test]
fn twenty_four_worker_kills_change_nothing() {
    // The served run goes first and is stopped a few generations after the
    // last kill; the reference is then the same run standalone for exactly
    // the generations the served one stored (a run's first k generations do
    // not depend on how many follow). Every generation a kill touched is
    // compared, and the test does not wait for the rest of a run long
    // enough to outlast 24 kills on a fast machine.
    let dir = TempDir::new("faults-workers");
    let (name, population) = ("worker-kills", 300);
    let toml = experiment(&dir, name, population, 800);
    let port = free_port();
    let db = dir.join("served.sqlite");
    let mut m = start_master(&dir, port, &db, &[], "master.log");
    let mut workers: Vec<Proc> = (0..3)
        .map(|i| start_worker(&dir, port, &format!("w{i}-0"), &[]))
        .collect();
    submit(port, &toml);
    let mut s = Schedule(2026);
    let mut kills = 0;
    let mut generations_hit = std::collections::BTreeSet::new();
    while kills < 24 {
        std::thread::sleep(s.millis(300, 1300));
        assert!(
            !done(&db),
            "the run finished after {kills} kills: lengthen it"
        );
        let i = (s.next() % workers.len() as u64) as usize;
        workers[i].kill();
        generations_hit.insert(max_generation(&db));
        kills += 1;
        workers[i] = start_worker(&dir, port, &format!("w{i}-{kills}"), &[]);
    }
    let last_hit = max_generation(&db);
    wait_until(
        Duration::from_secs(300),
        "generations after the last kill",
        || max_generation(&db) >= last_hit + GENERATIONS_AFTER_THE_LAST_KILL,
    );
    assert!(!done(&db), "the run finished: lengthen it");
    m.kill();
    workers.iter_mut().for_each(Proc::kill);
    let served = history(&db);
    let stored = served.len() as u32;
    assert!(stored > last_hit, "{stored} generations stored");
    // The same experiment (name, seed, domain, method), cut to the stored generations.
    let cut = dir.join("cut");
    std::fs::create_dir_all(&cut).unwrap();
    let cut_toml = experiment_at(cut.join(format!("{name}.toml")), name, population, stored);
    let reference = standalone_history(&dir, &cut_toml, 2);
    assert_eq!(
        reference.len(),
        served.len(),
        "generations in the reference"
    );
    assert_eq!(served, reference, "history after {kills} worker kills");
    assert!(
        generations_hit.len() >= 10,
        "kills landed in only {} generations",
        generations_hit.len()
    );
}

#[test]
fn six_master_kills_one_inside_a_checkpoint_change_nothing() {
    let dir = TempDir::new("faults-master");
    let toml = experiment(&dir, "master-kills", 150, 300);
    let reference = standalone_history(&dir, &toml, 2);
    let port = free_port();
    let db = dir.join("served.sqlite");
    let _w1 = start_worker(&dir, port, "w1", &[]);
    let _w2 = start_worker(&dir, port, "w2", &[]);
    let mut s = Schedule(7);
    let mut m = start_master(&dir, port, &db, &[], "master-0.log");
    submit(port, &toml);
    let mut kills = 0;
    while kills < 5 {
        std::thread::sleep(s.millis(300, 1500));
        assert!(
            !done(&db),
            "the run finished after {kills} kills: lengthen it"
        );
        m.kill();
        kills += 1;
        m = start_master(&dir, port, &db, &[], &format!("master-{kills}.log"));
    }
    // The sixth kill lands inside a generation's transaction: the hook holds
    // it open after the checkpoint row is written, before the commit.
    m.kill();
    let before = max_generation(&db);
    kill_inside_a_write(
        &dir,
        port,
        &db,
        &[],
        "MBH_FAULT_CHECKPOINT_DELAY_MS",
        "checkpoint",
    );
    kills += 1;
    assert_eq!(
        max_generation(&db),
        before,
        "the killed transaction left nothing behind"
    );
    let _m = start_master(&dir, port, &db, &[], "master-last.log");
    wait_done(&db, Duration::from_secs(300));
    assert_eq!(
        history(&db),
        reference,
        "history after {kills} master kills"
    );
}

/// The generation of the run's latest snapshot (0: none yet).
fn snapshot_generation(db: &Path) -> i64 {
    count(db, "SELECT coalesce(max(generation), 0) FROM checkpoints")
}

#[test]
fn master_kills_around_snapshots_change_nothing() {
    const EVERY: &str = "5";
    let dir = TempDir::new("faults-snapshots");
    let toml = experiment(&dir, "snapshot-kills", 150, 120);
    let reference = standalone_history(&dir, &toml, 2);
    let port = free_port();
    let db = dir.join("served.sqlite");
    let _w1 = start_worker(&dir, port, "w1", &[]);
    let _w2 = start_worker(&dir, port, "w2", &[]);
    let flags = ["--snapshot-generations", EVERY];
    let mut m = start_master(&dir, port, &db, &flags, "master-0.log");
    submit(port, &toml);
    let poll = |what: &str, f: &mut dyn FnMut() -> bool| {
        let end = Instant::now() + Duration::from_secs(120);
        while !f() {
            assert!(Instant::now() < end, "timed out waiting for {what}");
            assert!(!done(&db), "the run finished before {what}: lengthen it");
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    for round in 0..2 {
        // Right after a snapshot commits: nothing or little to replay.
        let seen = snapshot_generation(&db);
        poll("a new snapshot", &mut || snapshot_generation(&db) > seen);
        m.kill();
        m = start_master(&dir, port, &db, &flags, &format!("master-a{round}.log"));
        // Just before the next: the log holds the most steps.
        let base = snapshot_generation(&db);
        poll("the step before the next snapshot", &mut || {
            max_generation(&db) as i64 >= base + 4
        });
        m.kill();
        assert!(
            count(&db, "SELECT count(*) FROM results") >= 3,
            "the restart has logged steps to replay"
        );
        m = start_master(&dir, port, &db, &flags, &format!("master-b{round}.log"));
    }
    // Inside a snapshot's transaction: the hook holds it open after the
    // snapshot row is written, before the commit.
    m.kill();
    let (generation, snapshot) = (max_generation(&db), snapshot_generation(&db));
    kill_inside_a_write(
        &dir,
        port,
        &db,
        &flags,
        "MBH_FAULT_SNAPSHOT_DELAY_MS",
        "snapshot",
    );
    assert_eq!(
        snapshot_generation(&db),
        snapshot,
        "the killed snapshot left nothing behind"
    );
    assert!(max_generation(&db) < generation + 5);
    let _m = start_master(&dir, port, &db, &flags, "master-last.log");
    wait_done(&db, Duration::from_secs(300));
    assert_eq!(history(&db), reference, "history after 5 master kills");
    assert_eq!(
        count(&db, "SELECT count(*) FROM results"),
        0,
        "a finished run is stored whole, with no log"
    );
}

/// A counter of the master's metrics page, 0 until it is first exported.
fn metric(port: u16, name: &str) -> f64 {
    metric_value(&metrics_text(port), name).unwrap_or(0.0)
}

#[test]
fn a_stalled_workers_stale_results_are_ignored_and_counted() {
    let dir = TempDir::new("faults-stall");
    let toml = experiment(&dir, "stall", 150, 60);
    let reference = standalone_history(&dir, &toml, 1);
    let port = free_port();
    let mport = free_port();
    let db = dir.join("served.sqlite");
    // Leases expire 1 s after they are due; a worker is only dropped after
    // 3 silent heartbeat intervals (15 s), so the stalled one keeps its session.
    let metrics = format!("127.0.0.1:{mport}");
    let _m = start_master(
        &dir,
        port,
        &db,
        &[
            "--lease-min-secs",
            "1",
            "--heartbeat-ms",
            "5000",
            "--metrics",
            &metrics,
        ],
        "master.log",
    );
    let stalled = start_worker(&dir, port, "stalled", &[]);
    submit(port, &toml);
    wait_until(Duration::from_secs(60), "generation 3", || {
        max_generation(&db) >= 3
    });
    stalled.signal(19); // SIGSTOP, holding leases
    let _w = start_worker(&dir, port, "healthy", &[]);
    std::thread::sleep(Duration::from_secs(4));
    stalled.signal(18); // SIGCONT: it finishes and sends results of requeued leases
    wait_until(Duration::from_secs(60), "a stale result", || {
        metric(mport, "mbh_stale_results_total") >= 1.0
    });
    wait_done(&db, Duration::from_secs(300));
    let stale = metric(mport, "mbh_stale_results_total");
    assert!(stale >= 1.0);
    eprintln!("stale results ignored: {stale}");
    assert_eq!(history(&db), reference);
}

#[test]
fn workers_joining_and_leaving_change_nothing() {
    let dir = TempDir::new("faults-churn");
    let toml = experiment(&dir, "churn", 150, 300);
    let reference = standalone_history(&dir, &toml, 1);
    let port = free_port();
    let db = dir.join("served.sqlite");
    let _m = start_master(&dir, port, &db, &[], "master.log");
    submit(port, &toml);
    let mut s = Schedule(99);
    let mut live: Vec<Proc> = vec![start_worker(&dir, port, "first", &[])];
    let (mut joined, mut left) = (1, 0);
    while joined < 8 {
        std::thread::sleep(s.millis(200, 800));
        assert!(!done(&db), "finished after {joined} joins: lengthen it");
        if live.len() < 3 {
            joined += 1;
            live.push(start_worker(&dir, port, &format!("join-{joined}"), &[]));
        } else {
            // A graceful leave: SIGTERM finishes the live leases, then exits 0.
            let mut w = live.remove((s.next() % live.len() as u64) as usize);
            w.signal(15);
            let status = w
                .wait_exit(Duration::from_secs(60))
                .expect("the worker exits");
            assert!(status.success(), "a SIGTERMed worker exits 0: {status:?}");
            left += 1;
        }
    }
    wait_done(&db, Duration::from_secs(300));
    assert!(left >= 3, "{left} workers left");
    assert_eq!(history(&db), reference);
}
