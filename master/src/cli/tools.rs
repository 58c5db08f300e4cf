//! `master bench-master` and `master backup`.

use std::path::Path;

use anyhow::{Context, bail};
use master::store::Store;
use proto::outln;

use super::args::BenchMasterArgs;

/// Measures the master's own cost with bench-only sessions and prints it.
pub(super) async fn bench_master(a: BenchMasterArgs) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("cannot find this executable")?;
    let experiment = match &a.experiment {
        Some(p) => Some(
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?,
        ),
        None => None,
    };
    let options = master::bench::BenchOptions {
        connections: a.connections,
        slots: a.slots,
        seconds: a.seconds,
        eval_ms: a.eval_ms,
        experiment,
        restart: a.restart,
        snapshot_generations: a.snapshot_generations,
        snapshot_seconds: a.snapshot_seconds,
    };
    let b = master::bench::run(&exe, &options).await?;
    if a.json {
        outln!("{}", serde_json::to_string(&b)?)?;
        return Ok(());
    }
    let answers = if b.eval_ms > 0.0 {
        format!("simulated slots of {} ms per genome", b.eval_ms)
    } else {
        "instant answers".to_string()
    };
    outln!(
        "master overhead, bench-only client ({answers}): {} sessions x {} slots, {} runs, {:.1} s",
        b.connections,
        b.slots,
        b.runs,
        b.seconds
    )?;
    if b.snapshot_generations.is_some() || b.snapshot_seconds.is_some() {
        let serve = master::service::SnapshotPolicy::default();
        outln!(
            "snapshots per run           every {} generations and every {} s",
            b.snapshot_generations.unwrap_or(serve.generations),
            b.snapshot_seconds.unwrap_or(serve.interval.as_secs_f64())
        )?;
    }
    outln!(
        "evaluations/s sustained     {:>12.0}",
        b.evaluations_per_second
    )?;
    outln!(
        "master CPU per evaluation   {:>12.2} us ({:.1} CPU-seconds for {} evaluations)",
        b.master_cpu_micros_per_evaluation,
        b.master_cpu_seconds,
        b.evaluations
    )?;
    outln!(
        "master memory               {:>12.0} MiB resident ({:.0} MiB peak)",
        b.master_rss_mib,
        b.master_peak_rss_mib
    )?;
    if let (Some(u), Some(n)) = (b.slot_utilisation, b.nominal_utilisation) {
        outln!(
            "slot utilisation            {:>12.1} % of slot time with work ({:.1} % at the nominal {} ms each)",
            u * 100.0,
            n * 100.0,
            b.eval_ms
        )?;
    }
    if let Some((p50, p99)) = b.lease_rtt_ms {
        outln!("lease round trip            {p50:>12.1} ms p50, {p99:.1} ms p99")?;
    }
    if let Some(c) = b.concurrent_applies {
        outln!(
            "generations applied         {:>12.1} % while another run's was being applied",
            c * 100.0
        )?;
    }
    if let Some(t) = b.restart_to_first_lease_seconds {
        outln!("restart to first lease      {t:>12.2} s (after SIGKILL)")?;
    }
    outln!(
        "dual-task 1M evaluation     {:>12.1} us on one worker core",
        b.dual_task_evaluation_micros
    )?;
    outln!(
        "master share of one eval    {:>12.2} %",
        b.master_share_of_evaluation * 100.0
    )?;
    Ok(())
}

/// Copies a database with SQLite's online backup, never over an existing file.
pub(super) fn backup(db: &Path, out: &Path) -> anyhow::Result<()> {
    if out.exists() {
        bail!(
            "{} exists; the backup will not overwrite a file",
            out.display()
        );
    }
    Store::backup(db, out)?;
    outln!("backed up {} to {}", db.display(), out.display())?;
    Ok(())
}
