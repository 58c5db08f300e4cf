//! `master serve`: the service on one port until SIGTERM or Ctrl-C.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, bail};
use master::scheduler::SchedulerConfig;
use master::service::{Master, ServeOptions, SnapshotPolicy, serve as serve_master};
use proto::process::{LogFormat, init_logging, shutdown_signal};
use proto::transport::read_token;
use tokio::net::TcpListener;

use super::args::ServeArgs;

/// Opens the database, serves, and drains on a shutdown signal.
pub(super) async fn serve(a: ServeArgs, log: LogFormat) -> anyhow::Result<()> {
    init_logging(log, "info");
    let token = a.token_file.as_deref().map(read_token).transpose()?;
    if a.heartbeat_ms == 0 {
        bail!("--heartbeat-ms must be at least 1");
    }
    if !(0.0..=1.0).contains(&a.audit_rate) {
        bail!(
            "--audit-rate must be a share from 0 to 1, not {}",
            a.audit_rate
        );
    }
    let opts = ServeOptions {
        db: a.db.clone(),
        token,
        tls: a.tls_cert.zip(a.tls_key),
        metrics: a.metrics,
        scheduler: SchedulerConfig {
            heartbeat: Duration::from_millis(a.heartbeat_ms),
            min_deadline: Duration::from_secs(a.lease_min_secs),
            audit_rate: a.audit_rate,
            ..SchedulerConfig::default()
        },
        snapshots: SnapshotPolicy {
            generations: a.snapshot_generations,
            interval: Duration::try_from_secs_f64(a.snapshot_seconds)
                .ok()
                .filter(|d| !d.is_zero())
                .context("--snapshot-seconds must be a positive number of seconds")?,
        },
        compression: a.work_compression,
    };
    let tls = opts.tls.clone();
    let master: Arc<Master> = tokio::task::spawn_blocking(move || Master::open(&opts)).await??;
    if let Some(addr) = a.metrics {
        master::metrics::install(addr).map_err(|e| anyhow::anyhow!("metrics on {addr}: {e}"))?;
    }
    let live = match a.live {
        Some(addr) => {
            let l = TcpListener::bind(addr)
                .await
                .with_context(|| format!("cannot listen on {addr} for the live page"))?;
            tracing::info!(%addr, "live page serving");
            Some(tokio::spawn(master::service::live::serve_live(
                Arc::clone(&master),
                l,
                std::future::pending(),
            )))
        }
        None => None,
    };
    let listen = a.listen;
    let listener = TcpListener::bind(listen)
        .await
        .with_context(|| format!("cannot listen on {listen}"))?;
    tracing::info!(%listen, db = %a.db.display(), fingerprint = %master.fingerprint, "master serving");
    serve_master(master, listener, tls, shutdown_signal()).await?;
    if let Some(task) = live {
        task.abort();
    }
    tracing::info!("master stopped");
    Ok(())
}
