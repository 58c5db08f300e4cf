//! Standalone mode as a library: a loopback master and local workers in this process, talking real gRPC.
//!
//! Like Ballista's `standalone.rs`, this is the distributed system, not a
//! second implementation of it: the master is [`crate::service::serve`] on
//! a loopback port and each local worker is `worker::connect::run`, a real
//! gRPC client of that port. [`Standalone::start`] returns a handle; the
//! caller submits and watches through [`Standalone::target`] like any
//! other client, then calls [`Standalone::shutdown`].

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use proto::transport::{Target, TransportError};
use tokio::net::TcpListener;
use tokio::sync::{oneshot, watch};
use tokio::task::JoinHandle;

use crate::scheduler::SchedulerConfig;
use crate::service::{Master, ServeError, ServeOptions, serve};

/// Connection attempts a local worker makes before giving up (its master is in this process).
const LOCAL_WORKER_ATTEMPTS: u32 = 50;
/// How long shutdown waits for the local workers to finish their leases.
const WORKER_STOP_WAIT: Duration = Duration::from_secs(10);
/// How long shutdown waits for the master to drain and checkpoint.
const SERVER_STOP_WAIT: Duration = Duration::from_secs(35);

/// What to start.
#[derive(Debug, Clone)]
pub struct StandaloneOptions {
    /// The SQLite file (created if absent; unfinished runs in it resume).
    pub db: PathBuf,
    /// Local workers.
    pub workers: usize,
    /// Evaluation threads per local worker.
    pub slots: usize,
    /// Where to serve the live page, if anywhere.
    pub live: Option<SocketAddr>,
}

/// Why the standalone system could not start.
#[derive(Debug, thiserror::Error)]
pub enum StandaloneError {
    /// Zero workers or slots.
    #[error("--local-workers and --slots must be at least 1")]
    NoWorkers,
    /// The master could not open its database.
    #[error(transparent)]
    Serve(#[from] ServeError),
    /// No loopback port.
    #[error("cannot bind a loopback port: {0}")]
    Bind(std::io::Error),
    /// The live page's address cannot be bound.
    #[error("cannot listen on {addr} for the live page: {source}")]
    Live {
        /// The address asked for.
        addr: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// The loopback address is not a usable URL (cannot happen).
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// Opening the master on a blocking thread was lost.
    #[error("starting the master: {0}")]
    Join(String),
}

/// A running standalone system.
pub struct Standalone {
    addr: SocketAddr,
    target: Target,
    stop_server: oneshot::Sender<()>,
    server: JoinHandle<Result<(), ServeError>>,
    stop_workers: watch::Sender<bool>,
    workers: Vec<JoinHandle<Result<(), worker::connect::ConnectError>>>,
    live: Option<JoinHandle<std::io::Result<()>>>,
}

impl Standalone {
    /// Opens the database, serves it on a loopback port and connects the local workers.
    pub async fn start(opts: &StandaloneOptions) -> Result<Standalone, StandaloneError> {
        if opts.workers == 0 || opts.slots == 0 {
            return Err(StandaloneError::NoWorkers);
        }
        let serve_opts = ServeOptions {
            db: opts.db.clone(),
            token: None,
            tls: None,
            metrics: None,
            scheduler: SchedulerConfig::default(),
            snapshots: Default::default(),
            compression: Default::default(),
        };
        let master = tokio::task::spawn_blocking(move || Master::open(&serve_opts))
            .await
            .map_err(|e| StandaloneError::Join(e.to_string()))??;
        let listener = TcpListener::bind("127.0.0.1:0")
            .await
            .map_err(StandaloneError::Bind)?;
        let addr = listener.local_addr().map_err(StandaloneError::Bind)?;
        let live = match opts.live {
            Some(at) => {
                let l = TcpListener::bind(at)
                    .await
                    .map_err(|source| StandaloneError::Live { addr: at, source })?;
                Some(tokio::spawn(crate::service::live::serve_live(
                    std::sync::Arc::clone(&master),
                    l,
                    std::future::pending(),
                )))
            }
            None => None,
        };
        let url = format!("http://{addr}");
        let (stop_server, stopped) = oneshot::channel::<()>();
        let server = tokio::spawn(serve(master, listener, None, async {
            let _ = stopped.await;
        }));
        let (stop_workers, stop_rx) = watch::channel(false);
        let workers = (0..opts.workers)
            .map(|i| {
                let opts = worker::connect::ConnectOptions {
                    url: url.clone(),
                    slots: opts.slots,
                    name: format!("local-{i}"),
                    token: None,
                    tls_ca: None,
                    max_attempts: Some(LOCAL_WORKER_ATTEMPTS),
                };
                tokio::spawn(worker::connect::run(opts, stop_rx.clone()))
            })
            .collect();
        Ok(Standalone {
            addr,
            target: Target::new(&url, None, None)?,
            stop_server,
            server,
            stop_workers,
            workers,
            live,
        })
    }

    /// The loopback address the master serves on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// How a client reaches the master.
    pub fn target(&self) -> &Target {
        &self.target
    }

    /// Stops the local workers (they finish their leases), then the master
    /// (it drains and checkpoints), each within a bounded wait.
    pub async fn shutdown(self) {
        let _ = self.stop_workers.send(true);
        for w in self.workers {
            let _ = tokio::time::timeout(WORKER_STOP_WAIT, w).await;
        }
        let _ = self.stop_server.send(());
        let _ = tokio::time::timeout(SERVER_STOP_WAIT, self.server).await;
        if let Some(live) = self.live {
            live.abort();
        }
    }
}
