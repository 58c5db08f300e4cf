//! The `master` command line's arguments (clap derive): `--help` is the manual.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use common::{Domain, Method, ProfileKind};
use master::report::ExportFormat;
use master::service::WorkCompression;
use master::source::Source;
use proto::process::LogFormat;
use proto::transport::{Target, read_token};

/// The master's command line.
#[derive(Debug, Parser)]
#[command(
    name = "master",
    version,
    about = "MB-HyperNEAT master: evolution service, standalone runs and client"
)]
pub(crate) struct Cli {
    /// Log format.
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    pub(crate) log_format: LogFormat,
    /// The command.
    #[command(subcommand)]
    pub(crate) command: Command,
}

/// Where and how a client reaches the master.
#[derive(Debug, Clone, Args)]
pub(crate) struct ClientArgs {
    /// The master's address.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub(crate) addr: String,
    /// File holding the bearer token.
    #[arg(long)]
    pub(crate) token_file: Option<PathBuf>,
    /// CA certificate (PEM) of a TLS master.
    #[arg(long)]
    pub(crate) tls_ca: Option<PathBuf>,
}

/// Where reading commands find stored experiments: a database file, or a master.
#[derive(Debug, Clone, Args)]
pub(crate) struct SourceArgs {
    /// Read this database file directly (it may be in use by a master).
    #[arg(long)]
    pub(crate) db: Option<PathBuf>,
    #[command(flatten)]
    pub(crate) client: ClientArgs,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Serve Control, Work, health and reflection on one port.
    Serve(ServeArgs),
    /// Run an experiment on this machine: a loopback master and local workers.
    Run(RunArgs),
    /// Submit an experiment TOML to a master.
    Submit(SubmitArgs),
    /// Show all runs, or one.
    Status {
        /// A run id.
        run: Option<u64>,
        #[command(flatten)]
        client: ClientArgs,
    },
    /// Follow a run generation by generation.
    Watch {
        /// The run id.
        run: u64,
        #[command(flatten)]
        client: ClientArgs,
    },
    /// Cancel a run.
    Cancel {
        /// The run id.
        run: u64,
        #[command(flatten)]
        client: ClientArgs,
    },
    /// Resume a paused or cancelled run.
    Resume {
        /// The run id.
        run: u64,
        #[command(flatten)]
        client: ClientArgs,
    },
    /// List connected workers, and the quarantined worker names.
    Workers {
        #[command(flatten)]
        client: ClientArgs,
    },
    /// Let a worker name that an audit quarantined have work again.
    Release {
        /// The worker name (as `master workers` lists it).
        name: String,
        #[command(flatten)]
        client: ClientArgs,
    },
    /// Check the master's gRPC health (exit 0 when serving).
    Health {
        #[command(flatten)]
        client: ClientArgs,
    },
    /// Benchmark the master's own cost: a scratch `master serve` driven by
    /// bench-only clients that answer every lease at once with synthetic
    /// fitness; prints evaluations/s and master CPU per evaluation.
    BenchMaster(BenchMasterArgs),
    /// The paper's tests on your own data: CSV of group,value -> JSON
    /// (Kruskal-Wallis, pairwise Mann-Whitney U, Bonferroni).
    Stats {
        /// The CSV file.
        file: PathBuf,
    },
    /// Write an experiment's report: report.html (figures, tables), one
    /// SVG per domain, CSV and JSON of every number shown.
    Report(ReportArgs),
    /// Export an experiment's full history: every generation of every run.
    Export(ExportArgs),
    /// Write a self-contained HTML page animating a champion's episode:
    /// `--run ID [--generation G]`, or any genome with `--genome FILE
    /// --domain D --method M`.
    Replay(ReplayArgs),
    /// Copy a database with SQLite's online backup (safe while serving).
    Backup {
        /// The database.
        #[arg(long)]
        db: PathBuf,
        /// The copy.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Serve Control, Work, health and reflection on one port.
#[derive(Debug, Args)]
pub(crate) struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub(crate) listen: SocketAddr,
    /// SQLite file (created if absent).
    #[arg(long, default_value = "mbh.sqlite")]
    pub(crate) db: PathBuf,
    /// Serve Prometheus metrics on this address.
    #[arg(long)]
    pub(crate) metrics: Option<SocketAddr>,
    /// Serve the live page (experiments, runs, workers, evaluations/s,
    /// fitness so far; read-only, no token) on this address.
    #[arg(long)]
    pub(crate) live: Option<SocketAddr>,
    /// Require this bearer token (file) for Work and mutating Control calls.
    #[arg(long)]
    pub(crate) token_file: Option<PathBuf>,
    /// TLS certificate (PEM); needs --tls-key.
    #[arg(long, requires = "tls_key")]
    pub(crate) tls_cert: Option<PathBuf>,
    /// TLS private key (PEM); needs --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub(crate) tls_key: Option<PathBuf>,
    /// Heartbeat interval asked of workers, ms.
    #[arg(long, default_value_t = 2000)]
    pub(crate) heartbeat_ms: u64,
    /// Shortest lease deadline, seconds.
    #[arg(long, default_value_t = 30)]
    pub(crate) lease_min_secs: u64,
    /// Store each run's full state at least every this many generations;
    /// in between only each generation's results are stored, and a restart
    /// replays them (docs/reliability.md).
    #[arg(long, default_value_t = 25, value_parser = clap::value_parser!(u32).range(1..))]
    pub(crate) snapshot_generations: u32,
    /// ... and at least this often per run, seconds.
    #[arg(long, default_value_t = 60.0)]
    pub(crate) snapshot_seconds: f64,
    /// Compress leases to workers that accept it (gRPC negotiation); worth
    /// it only where the network, not the master's CPU, is the limit.
    #[arg(long, value_enum, default_value_t = WorkCompression::None)]
    pub(crate) work_compression: WorkCompression,
    /// Share of each generation's genomes evaluated again by a worker of
    /// another name and compared bit for bit; 0 turns audits off
    /// (docs/reliability.md).
    #[arg(long, default_value_t = master::scheduler::DEFAULT_AUDIT_RATE)]
    pub(crate) audit_rate: f64,
}

/// Run an experiment on this machine: a loopback master and local workers.
#[derive(Debug, Args)]
pub(crate) struct RunArgs {
    /// Experiment TOML.
    pub(crate) file: PathBuf,
    /// Local workers (each a real gRPC client in this process).
    #[arg(long, default_value_t = 2)]
    pub(crate) local_workers: usize,
    /// Evaluation threads per local worker.
    #[arg(long, default_value_t = 1)]
    pub(crate) slots: usize,
    /// SQLite file.
    #[arg(long, default_value = "mbh.sqlite")]
    pub(crate) db: PathBuf,
    /// Directory for the summary.
    #[arg(long, default_value = "out")]
    pub(crate) out: PathBuf,
    /// Serve the live page on this address while the experiment runs
    /// (read-only), e.g. 127.0.0.1:8080.
    #[arg(long)]
    pub(crate) live: Option<std::net::SocketAddr>,
}

/// Submit an experiment TOML to a master.
#[derive(Debug, Args)]
pub(crate) struct SubmitArgs {
    /// Experiment TOML.
    pub(crate) file: PathBuf,
    /// Validate and print the runs without creating them.
    #[arg(long)]
    pub(crate) dry_run: bool,
    #[command(flatten)]
    pub(crate) client: ClientArgs,
}

/// Benchmark the master's own cost: a scratch `master serve` driven by
/// bench-only clients that answer every lease at once with synthetic
/// fitness; prints evaluations/s and master CPU per evaluation.
#[derive(Debug, Args)]
pub(crate) struct BenchMasterArgs {
    /// Instant-answer sessions.
    #[arg(long, default_value_t = 8)]
    pub(crate) connections: usize,
    /// Slots each session announces.
    #[arg(long, default_value_t = 16)]
    pub(crate) slots: u32,
    /// Measured seconds (after a 2 s warm-up, 5 s with --eval-ms).
    #[arg(long, default_value_t = 10.0)]
    pub(crate) seconds: f64,
    /// Simulate a cluster: each slot takes this long per genome (a timer,
    /// no computation) instead of answering at once; prints slot utilisation.
    #[arg(long, default_value_t = 0.0)]
    pub(crate) eval_ms: f64,
    /// Drive this experiment TOML instead of the built-in 16-run dual task
    /// (for example experiments/paper.toml: all 960 runs in one master).
    #[arg(long)]
    pub(crate) experiment: Option<PathBuf>,
    /// After the window, SIGKILL the master and time a restart on its
    /// database until the first lease.
    #[arg(long)]
    pub(crate) restart: bool,
    /// The bench master's `serve --snapshot-generations` (serve's default
    /// if not given).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub(crate) snapshot_generations: Option<u32>,
    /// The bench master's `serve --snapshot-seconds` (serve's default if
    /// not given).
    #[arg(long)]
    pub(crate) snapshot_seconds: Option<f64>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub(crate) json: bool,
}

/// Write an experiment's report: report.html (figures, tables), one
/// SVG per domain, CSV and JSON of every number shown.
#[derive(Debug, Args)]
pub(crate) struct ReportArgs {
    /// The experiment id.
    #[arg(long)]
    pub(crate) experiment: u64,
    #[command(flatten)]
    pub(crate) source: SourceArgs,
    /// Output directory (created if missing).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// The replicate whose species the species figure stacks, per method.
    #[arg(long, default_value_t = 0)]
    pub(crate) species_replicate: u32,
}

/// Export an experiment's full history: every generation of every run.
#[derive(Debug, Args)]
pub(crate) struct ExportArgs {
    /// The experiment id.
    #[arg(long)]
    pub(crate) experiment: u64,
    #[command(flatten)]
    pub(crate) source: SourceArgs,
    /// csv or jsonl.
    #[arg(long, value_enum, default_value_t = ExportFormat::Csv)]
    pub(crate) format: ExportFormat,
    /// Output file (default: standard output).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
}

/// Write a self-contained HTML page animating a champion's episode:
/// `--run ID [--generation G]`, or any genome with `--genome FILE
/// --domain D --method M`.
#[derive(Debug, Args)]
pub(crate) struct ReplayArgs {
    /// The run whose champion to show.
    #[arg(long, conflicts_with_all = ["genome", "domain", "method", "profile"], required_unless_present = "genome")]
    pub(crate) run: Option<u64>,
    /// The generation (default: the latest).
    #[arg(long, requires = "run")]
    pub(crate) generation: Option<u32>,
    /// A genome JSON file instead of a stored champion.
    #[arg(long, requires_all = ["domain", "method"])]
    pub(crate) genome: Option<PathBuf>,
    /// The genome's domain.
    #[arg(long)]
    pub(crate) domain: Option<Domain>,
    /// The genome's method.
    #[arg(long)]
    pub(crate) method: Option<Method>,
    /// The genome's profile (default corrected).
    #[arg(long)]
    pub(crate) profile: Option<ProfileKind>,
    #[command(flatten)]
    pub(crate) source: SourceArgs,
    /// The HTML file to write.
    #[arg(long, required_unless_present = "svg")]
    pub(crate) out: Option<PathBuf>,
    /// Also (or only) write the networks as standalone SVG files into this
    /// directory: cppn.svg and one file per brain.
    #[arg(long)]
    pub(crate) svg: Option<PathBuf>,
}

impl ClientArgs {
    /// The master these arguments name, with its CA certificate and token read.
    pub(crate) fn target(&self) -> anyhow::Result<Target> {
        let token = self.token_file.as_deref().map(read_token).transpose()?;
        Ok(Target::new(
            &self.addr,
            self.tls_ca.as_deref(),
            token.as_deref(),
        )?)
    }
}

impl SourceArgs {
    /// The database file if `--db` is given, otherwise the master.
    pub(crate) fn source(&self) -> anyhow::Result<Source> {
        Ok(match &self.db {
            Some(db) => Source::Database(db.clone()),
            None => Source::Master(Box::new(self.client.target()?)),
        })
    }
}
