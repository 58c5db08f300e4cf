//! The load test (ignored by default; docs/reliability.md has its figures):
//! 100 concurrent runs of a tiny experiment, 8 worker processes on loopback,
//! bounded in time. Reports evaluations/s, the p99 lease round trip and the
//! master's RSS at start and end, and asserts zero lost or duplicated
//! evaluations and RSS growth within [`RSS_GROWTH_BOUND_KIB`].
//!
//! `MBH_BIN_DIR=$PWD/target/release cargo nextest run -p e2e --test load --run-ignored ignored-only`

use std::path::Path;
use std::time::{Duration, Instant};

use e2e::*;

/// Concurrent runs.
const RUNS: u32 = 100;
/// Worker processes.
const WORKERS: usize = 8;
/// Generations per run.
const GENERATIONS: u32 = 20;
/// Population of each run.
const POPULATION: u64 = 30;
/// Most the master's resident set may grow from the submitted experiment to
/// its end: every run's population, checkpoints in flight and the caches.
const RSS_GROWTH_BOUND_KIB: u64 = 256 * 1024;

fn rss_kib(pid: u32) -> u64 {
    proc_status(pid, "VmRSS")
        .and_then(|v| v.trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn metric(text: &str, name: &str) -> f64 {
    metric_value(text, name).unwrap_or(f64::NAN)
}

fn stored(db: &Path) -> (u64, u32, u32) {
    let c = rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .unwrap();
    c.query_row(
        "SELECT coalesce(sum(evaluations), 0), count(*), count(DISTINCT run_id) FROM generations",
        [],
        |r| Ok((r.get::<_, i64>(0)? as u64, r.get(1)?, r.get(2)?)),
    )
    .unwrap()
}

#[test]
#[ignore = "load test: minutes of 8 workers; see docs/reliability.md"]
fn one_hundred_runs_on_eight_workers() {
    let dir = TempDir::new("load");
    let toml = dir.join("load.toml");
    std::fs::write(
        &toml,
        format!(
            "name = \"load\"\nseed = 5\ndomains = [\"dual_task\"]\nmethods = [\"MT\", \"2M\"]\n\
             runs = {}\ngenerations = {GENERATIONS}\npopulation = {POPULATION}\n",
            RUNS / 2
        ),
    )
    .unwrap();
    let port = free_port();
    let mport = free_port();
    let db = dir.join("load.sqlite");
    let metrics = format!("127.0.0.1:{mport}");
    let m = start_master(&dir, port, &db, &["--metrics", &metrics], "master.log");
    let pid = m.child.id();
    let addr = format!("http://127.0.0.1:{port}");
    let o = run(
        "master",
        &["submit", toml.to_str().unwrap(), "--addr", &addr],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rss_start = rss_kib(pid);
    let started = Instant::now();
    let _workers: Vec<Proc> = (0..WORKERS)
        .map(|i| start_worker(&dir, port, &format!("w{i}"), &[]))
        .collect();
    let mut rss_peak = rss_start;
    let end = started + Duration::from_secs(900);
    while runs_done(&db) != (RUNS, RUNS) {
        assert!(
            Instant::now() < end,
            "not done in 900 s: {:?}",
            runs_done(&db)
        );
        rss_peak = rss_peak.max(rss_kib(pid));
        std::thread::sleep(Duration::from_millis(250));
    }
    let secs = started.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(1200)); // one metrics refresh
    let rss_end = rss_kib(pid);
    let text = metrics_text(mport);
    let (evaluations, generations, runs) = stored(&db);
    let applied = metric(&text, "mbh_evaluations_total");
    // Audits (a second worker's evaluation of a sampled genome, at the
    // default rate) count as evaluations too, one each, and are never stored.
    let audits = metric(&text, "mbh_audits_sent_total");
    let duplicates = metric(&text, "mbh_duplicate_evaluations_total");
    let stale = metric(&text, "mbh_stale_results_total");
    let p99 = metric(&text, "mbh_lease_rtt_seconds{quantile=\"0.99\"}");
    let p50 = metric(&text, "mbh_lease_rtt_seconds{quantile=\"0.5\"}");
    println!(
        "load: {RUNS} runs x {GENERATIONS} generations on {WORKERS} workers in {secs:.1} s: \
         {evaluations} evaluations, {:.0} evaluations/s; lease round trip p50 {:.1} ms, p99 {:.1} ms; \
         master RSS {rss_start} KiB at start, {rss_peak} KiB peak, {rss_end} KiB at end; \
         stale results {stale}, duplicates {duplicates}",
        evaluations as f64 / secs,
        p50 * 1e3,
        p99 * 1e3
    );
    assert_eq!(runs, RUNS, "every run stored generations");
    assert_eq!(generations, RUNS * GENERATIONS, "no generation lost");
    assert!(audits > 0.0, "the default audit rate sampled no genome");
    // The initial population (generation 0, evaluated before the first
    // logged generation) has no generation row: POPULATION per run.
    assert_eq!(
        applied as u64,
        evaluations + u64::from(RUNS) * POPULATION + audits as u64,
        "every applied evaluation is in a stored generation (or generation 0) once, or is an audit"
    );
    assert_eq!(duplicates, 0.0, "no evaluation arrived twice");
    assert!(p99.is_finite() && p99 > 0.0, "p99 {p99}");
    assert!(
        rss_end.saturating_sub(rss_start) <= RSS_GROWTH_BOUND_KIB,
        "the master grew from {rss_start} KiB to {rss_end} KiB"
    );
}
