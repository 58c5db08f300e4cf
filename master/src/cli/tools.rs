//! `master bench-master` and `master backup`.

use std::path::Path;

use anyhow::{Context, bail};
use master::store::Store;
use proto::outln;

use super::args::BenchMasterArgs;

/// Measures the master's own cost with instant-answer sessions and prints it.
pub(super) async fn bench_master(a: BenchMasterArgs) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("cannot find this executable")?;
    let b = master::bench::run(&exe, a.connections, a.slots, a.seconds).await?;
    if a.json {
        outln!("{}", serde_json::to_string(&b)?)?;
        return Ok(());
    }
    outln!(
        "master overhead, bench-only instant-answer client: {} sessions x {} slots, {:.1} s",
        b.connections,
        b.slots,
        b.seconds
    )?;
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
