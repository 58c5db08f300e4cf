//! The `master` command line: `serve`, the standalone `run`, the client
//! subcommands (`submit`, `status`, `watch`, `cancel`, `resume`, `workers`,
//! `health`), the analysis (`report`, `export`, `stats`) and `backup`.

use std::io::IsTerminal;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use common::{Domain, Method, ProfileKind};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use proto::v1;
use proto::{out, outln};
use tokio::net::TcpListener;
use tonic::service::Interceptor;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

use crate::experiment::ExperimentSpec;
use crate::report::ExportFormat;
use crate::report::data::ExperimentData;
use crate::scheduler::SchedulerConfig;
use crate::service::{Master, ServeOptions, serve};
use crate::store::Store;

/// The master's command line.
#[derive(Debug, Parser)]
#[command(
    name = "master",
    version,
    about = "MB-HyperNEAT master: evolution service, standalone runs and client"
)]
pub struct Cli {
    /// Log format.
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// Log output format.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

/// Where and how a client reaches the master.
#[derive(Debug, Clone, Args)]
pub struct ClientArgs {
    /// The master's address.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub addr: String,
    /// File holding the bearer token.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// CA certificate (PEM) of a TLS master.
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
}

/// Where reading commands find stored experiments: a database file, or a master.
#[derive(Debug, Clone, Args)]
pub struct SourceArgs {
    /// Read this database file directly (it may be in use by a master).
    #[arg(long)]
    pub db: Option<PathBuf>,
    #[command(flatten)]
    pub client: ClientArgs,
}

/// Loads an experiment from `--db` if given, otherwise from the master at `--addr`.
pub async fn load_experiment(src: &SourceArgs, id: u64) -> anyhow::Result<ExperimentData> {
    match &src.db {
        Some(db) => {
            let db = db.clone();
            tokio::task::spawn_blocking(move || -> anyhow::Result<ExperimentData> {
                let store = Store::open_existing(&db)?;
                Ok(ExperimentData::from_store(&store, id)?)
            })
            .await?
        }
        None => {
            let mut c = control_client(&src.client).await?;
            Ok(ExperimentData::from_master(&mut c, id).await?)
        }
    }
}

/// A stored champion's genome JSON, domain, method, profile and generation
/// (0 = the latest), from `--db` or the master.
async fn stored_champion(
    src: &SourceArgs,
    run: u64,
    generation: u32,
) -> anyhow::Result<(String, Domain, Method, ProfileKind, u32)> {
    let missing = move || {
        if generation == 0 {
            anyhow::anyhow!("run {run} has no completed generation yet")
        } else {
            anyhow::anyhow!("run {run} has no generation {generation}")
        }
    };
    match &src.db {
        Some(db) => {
            let db = db.clone();
            tokio::task::spawn_blocking(move || {
                let store = Store::open_existing(&db)?;
                let row = store.run(run)?;
                let (g, json, _) = store.champion(run, generation)?.ok_or_else(missing)?;
                Ok((json, row.plan.domain, row.plan.method, row.plan.profile, g))
            })
            .await?
        }
        None => {
            let mut c = control_client(&src.client).await?;
            let st = c
                .get_run(v1::GetRunRequest { run_id: run })
                .await
                .map_err(status_error)?
                .into_inner();
            let spec = st.spec.context("the master sent a run without its spec")?;
            let champion = c
                .get_champion(v1::GetChampionRequest {
                    run_id: run,
                    generation,
                })
                .await
                .map_err(status_error)?
                .into_inner();
            Ok((
                champion.genome_json,
                proto::domain_from_wire(spec.domain, "domain")?,
                proto::method_from_wire(spec.method, "method")?,
                proto::profile_from_wire(spec.profile, "profile")?,
                champion.generation,
            ))
        }
    }
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Serve Control, Work, health and reflection on one port.
    Serve {
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1:50051")]
        listen: SocketAddr,
        /// SQLite file (created if absent).
        #[arg(long, default_value = "mbh.sqlite")]
        db: PathBuf,
        /// Serve Prometheus metrics on this address.
        #[arg(long)]
        metrics: Option<SocketAddr>,
        /// Require this bearer token (file) for Work and mutating Control calls.
        #[arg(long)]
        token_file: Option<PathBuf>,
        /// TLS certificate (PEM); needs --tls-key.
        #[arg(long, requires = "tls_key")]
        tls_cert: Option<PathBuf>,
        /// TLS private key (PEM); needs --tls-cert.
        #[arg(long, requires = "tls_cert")]
        tls_key: Option<PathBuf>,
        /// Heartbeat interval asked of workers, ms.
        #[arg(long, default_value_t = 2000)]
        heartbeat_ms: u64,
        /// Shortest lease deadline, seconds.
        #[arg(long, default_value_t = 30)]
        lease_min_secs: u64,
    },
    /// Run an experiment on this machine: a loopback master and local workers.
    Run {
        /// Experiment TOML.
        file: PathBuf,
        /// Local workers (each a real gRPC client in this process).
        #[arg(long, default_value_t = 2)]
        local_workers: usize,
        /// Evaluation threads per local worker.
        #[arg(long, default_value_t = 1)]
        slots: usize,
        /// SQLite file.
        #[arg(long, default_value = "mbh.sqlite")]
        db: PathBuf,
        /// Directory for the summary.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
    /// Submit an experiment TOML to a master.
    Submit {
        /// Experiment TOML.
        file: PathBuf,
        /// Validate and print the runs without creating them.
        #[arg(long)]
        dry_run: bool,
        #[command(flatten)]
        client: ClientArgs,
    },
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
    /// List connected workers.
    Workers {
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
    BenchMaster {
        /// Instant-answer sessions.
        #[arg(long, default_value_t = 8)]
        connections: usize,
        /// Slots each session announces.
        #[arg(long, default_value_t = 16)]
        slots: u32,
        /// Measured seconds (after a 2 s warm-up).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// The paper's tests on your own data: CSV of group,value -> JSON
    /// (Kruskal-Wallis, pairwise Mann-Whitney U, Bonferroni).
    Stats {
        /// The CSV file.
        file: PathBuf,
    },
    /// Write an experiment's report: report.html (figures, tables), one
    /// SVG per domain, CSV and JSON of every number shown.
    Report {
        /// The experiment id.
        #[arg(long)]
        experiment: u64,
        #[command(flatten)]
        source: SourceArgs,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// Export an experiment's full history: every generation of every run.
    Export {
        /// The experiment id.
        #[arg(long)]
        experiment: u64,
        #[command(flatten)]
        source: SourceArgs,
        /// csv or jsonl.
        #[arg(long, value_enum, default_value_t = ExportFormat::Csv)]
        format: ExportFormat,
        /// Output file (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Write a self-contained HTML page animating a champion's episode:
    /// `--run ID [--generation G]`, or any genome with `--genome FILE
    /// --domain D --method M`.
    Replay {
        /// The run whose champion to show.
        #[arg(long, conflicts_with_all = ["genome", "domain", "method", "profile"], required_unless_present = "genome")]
        run: Option<u64>,
        /// The generation (default: the latest).
        #[arg(long, requires = "run")]
        generation: Option<u32>,
        /// A genome JSON file instead of a stored champion.
        #[arg(long, requires_all = ["domain", "method"])]
        genome: Option<PathBuf>,
        /// The genome's domain.
        #[arg(long)]
        domain: Option<Domain>,
        /// The genome's method.
        #[arg(long)]
        method: Option<Method>,
        /// The genome's profile (default corrected).
        #[arg(long)]
        profile: Option<ProfileKind>,
        #[command(flatten)]
        source: SourceArgs,
        /// The HTML file to write.
        #[arg(long)]
        out: PathBuf,
    },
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

/// Sets up logging: env filter (RUST_LOG), text or JSON.
pub fn init_logging(format: LogFormat, default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => b.try_init(),
        LogFormat::Json => b.json().try_init(),
    };
}

fn read_token(path: &Path) -> anyhow::Result<String> {
    let t = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read token file {}", path.display()))?;
    let t = t.trim().to_string();
    if t.is_empty() {
        bail!("token file {} is empty", path.display());
    }
    if t.chars().any(|c| c.is_control() || c == ' ') {
        bail!(
            "token file {} holds spaces or control characters",
            path.display()
        );
    }
    Ok(t)
}

/// Adds the bearer token to every request.
#[derive(Clone)]
pub struct Bearer(Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>);

impl Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// A Control client.
pub type ControlClient = v1::control_client::ControlClient<
    tonic::service::interceptor::InterceptedService<Channel, Bearer>,
>;

async fn channel(c: &ClientArgs) -> anyhow::Result<Channel> {
    let mut ep =
        Endpoint::from_shared(c.addr.clone()).with_context(|| format!("bad --addr {}", c.addr))?;
    ep = ep.connect_timeout(Duration::from_secs(5));
    if let Some(ca) = &c.tls_ca {
        let pem =
            std::fs::read(ca).with_context(|| format!("cannot read --tls-ca {}", ca.display()))?;
        ep = ep.tls_config(ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem)))?;
    }
    ep.connect()
        .await
        .with_context(|| format!("cannot connect to the master at {}", c.addr))
}

/// Connects a Control client.
pub async fn control_client(c: &ClientArgs) -> anyhow::Result<ControlClient> {
    let token = match &c.token_file {
        Some(p) => Some(
            format!("Bearer {}", read_token(p)?)
                .parse()
                .context("token is not a valid header value")?,
        ),
        None => None,
    };
    Ok(
        v1::control_client::ControlClient::with_interceptor(channel(c).await?, Bearer(token))
            .max_decoding_message_size(64 << 20),
    )
}

/// Creates an experiment from TOML text on the master.
async fn create_experiment(
    c: &mut ControlClient,
    toml: String,
) -> anyhow::Result<v1::CreateExperimentResponse> {
    let r = c
        .create_experiment(v1::CreateExperimentRequest {
            toml,
            dry_run: false,
        })
        .await;
    Ok(r.map_err(status_error)?.into_inner())
}

fn status_error(s: tonic::Status) -> anyhow::Error {
    anyhow::anyhow!("{:?}: {}", s.code(), s.message())
}

fn names(spec: &v1::RunSpec) -> (String, String) {
    let d = proto::domain_from_wire(spec.domain, "domain").map_or("?".into(), |d| d.to_string());
    let m = proto::method_from_wire(spec.method, "method").map_or("?".into(), |m| m.to_string());
    (d, m)
}

pub(crate) fn state_name(s: i32) -> &'static str {
    match v1::RunState::try_from(s) {
        Ok(v1::RunState::Pending) => "pending",
        Ok(v1::RunState::Running) => "running",
        Ok(v1::RunState::Paused) => "paused",
        Ok(v1::RunState::Done) => "done",
        Ok(v1::RunState::Cancelled) => "cancelled",
        _ => "?",
    }
}

fn status_table(runs: &[v1::RunStatus]) -> String {
    let mut s = format!(
        "{:>5} {:>4} {:<12} {:<4} {:>3} {:<9} {:>11} {:>10} {:>7} {:>10} {:>8}\n",
        "run",
        "exp",
        "domain",
        "meth",
        "rep",
        "state",
        "generation",
        "best",
        "species",
        "evals",
        "eta"
    );
    for r in runs {
        let spec = r.spec.unwrap_or_default();
        let (d, m) = names(&spec);
        let eta = if r.eta_seconds >= 0.0 {
            format!("{:.0}s", r.eta_seconds)
        } else {
            "-".into()
        };
        s += &format!(
            "{:>5} {:>4} {:<12} {:<4} {:>3} {:<9} {:>11} {:>10.6} {:>7} {:>10} {:>8}\n",
            spec.run_id,
            r.experiment_id,
            d,
            m,
            spec.replicate,
            state_name(r.state),
            format!("{}/{}", r.generation, spec.generations),
            r.best_fitness,
            r.species,
            r.evaluations,
            eta
        );
        if !r.pause_reason.is_empty() {
            s += &format!("      paused: {}\n", r.pause_reason);
        }
    }
    s
}

/// Runs the command line.
pub async fn main(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Serve {
            listen,
            db,
            metrics,
            token_file,
            tls_cert,
            tls_key,
            heartbeat_ms,
            lease_min_secs,
        } => {
            init_logging(cli.log_format, "info");
            let token = token_file.as_deref().map(read_token).transpose()?;
            if heartbeat_ms == 0 {
                bail!("--heartbeat-ms must be at least 1");
            }
            let scheduler = SchedulerConfig {
                heartbeat: Duration::from_millis(heartbeat_ms),
                min_deadline: Duration::from_secs(lease_min_secs),
                ..SchedulerConfig::default()
            };
            let tls = tls_cert.zip(tls_key);
            let opts = ServeOptions {
                db: db.clone(),
                token,
                tls: tls.clone(),
                metrics,
                scheduler,
            };
            let master = tokio::task::spawn_blocking(move || Master::open(&opts)).await??;
            if let Some(addr) = metrics {
                crate::metrics::install(addr)
                    .map_err(|e| anyhow::anyhow!("metrics on {addr}: {e}"))?;
            }
            let listener = TcpListener::bind(listen)
                .await
                .with_context(|| format!("cannot listen on {listen}"))?;
            tracing::info!(%listen, db = %db.display(), fingerprint = %master.fingerprint, "master serving");
            serve(master, listener, tls, shutdown_signal()).await?;
            tracing::info!("master stopped");
        }
        Command::Run {
            file,
            local_workers,
            slots,
            db,
            out,
        } => {
            init_logging(cli.log_format, "warn");
            standalone(&file, local_workers, slots, &db, &out).await?;
        }
        Command::Submit {
            file,
            dry_run,
            client,
        } => {
            let toml = std::fs::read_to_string(&file)
                .with_context(|| format!("cannot read {}", file.display()))?;
            let runs: Vec<v1::RunSpec> = if dry_run {
                // Validated and planned here: no master needed.
                let spec = ExperimentSpec::parse(&toml)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
                let plans = spec
                    .plan()
                    .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
                outln!("{} runs would be created:", plans.len())?;
                plans
                    .iter()
                    .map(|p| crate::service::control::spec_of(0, p))
                    .collect()
            } else {
                let r = create_experiment(&mut control_client(&client).await?, toml).await?;
                outln!(
                    "experiment {} created with {} runs:",
                    r.experiment_id,
                    r.runs.len()
                )?;
                r.runs
            };
            for s in &runs {
                let (d, m) = names(s);
                outln!(
                    "  run {:>5}  {:<12} {:<4} replicate {:>3}  population {:>4}  generations {}  seed {:#018x}",
                    s.run_id,
                    d,
                    m,
                    s.replicate,
                    s.population,
                    s.generations,
                    s.seed
                )?;
            }
        }
        Command::Status { run, client } => {
            let mut c = control_client(&client).await?;
            let runs = match run {
                Some(id) => vec![
                    c.get_run(v1::GetRunRequest { run_id: id })
                        .await
                        .map_err(status_error)?
                        .into_inner(),
                ],
                None => {
                    c.list_runs(v1::ListRunsRequest::default())
                        .await
                        .map_err(status_error)?
                        .into_inner()
                        .runs
                }
            };
            out!("{}", status_table(&runs))?;
        }
        Command::Watch { run, client } => {
            let mut c = control_client(&client).await?;
            let mut s = c
                .watch_run(v1::WatchRunRequest {
                    run_id: run,
                    from_generation: 1,
                })
                .await
                .map_err(status_error)?
                .into_inner();
            while let Some(g) = s.message().await.map_err(status_error)? {
                outln!(
                    "run {} generation {:>5}  champion {:.6}  best {:.6}  mean {:.6}  species {:>3}  modules {}  brains {}  {}",
                    g.run_id,
                    g.generation,
                    g.champion_fitness,
                    g.best_fitness,
                    g.mean_fitness,
                    g.species,
                    g.champion_modules,
                    g.champion_brains_used,
                    state_name(g.state)
                )?;
            }
        }
        Command::Cancel { run, client } => {
            let r = control_client(&client)
                .await?
                .cancel_run(v1::CancelRunRequest { run_id: run })
                .await;
            out!("{}", status_table(&[r.map_err(status_error)?.into_inner()]))?;
        }
        Command::Resume { run, client } => {
            let r = control_client(&client)
                .await?
                .resume_run(v1::ResumeRunRequest { run_id: run })
                .await;
            out!("{}", status_table(&[r.map_err(status_error)?.into_inner()]))?;
        }
        Command::Workers { client } => {
            let r = control_client(&client)
                .await?
                .list_workers(v1::ListWorkersRequest {})
                .await;
            let workers = r.map_err(status_error)?.into_inner().workers;
            outln!(
                "{:>6} {:<24} {:>5} {:>7} {:>12} {:>10}",
                "id",
                "name",
                "slots",
                "leases",
                "evaluations",
                "evals/s"
            )?;
            for w in workers {
                outln!(
                    "{:>6} {:<24} {:>5} {:>7} {:>12} {:>10.1}",
                    w.worker_id,
                    w.name,
                    w.slots,
                    w.live_leases,
                    w.evaluations,
                    w.evaluations_per_second
                )?;
            }
        }
        Command::Health { client } => {
            let ch = channel(&client).await?;
            let mut h = tonic_health::pb::health_client::HealthClient::new(ch);
            let r = h
                .check(tonic_health::pb::HealthCheckRequest {
                    service: String::new(),
                })
                .await
                .map_err(status_error)?
                .into_inner();
            if r.status != tonic_health::pb::health_check_response::ServingStatus::Serving as i32 {
                bail!("master is not serving (status {})", r.status);
            }
            outln!("serving")?;
        }
        Command::Report {
            experiment,
            source,
            out,
        } => {
            let data = load_experiment(&source, experiment).await?;
            let files =
                tokio::task::spawn_blocking(move || crate::report::write_report(&data, &out))
                    .await??;
            for a in &files.domains {
                let kw = a.kruskal_wallis.map_or("-".into(), |k| {
                    format!("Kruskal-Wallis H = {:.3}, p = {:.3e}", k.h, k.p)
                });
                let order: Vec<&str> = a.order.iter().map(|m| m.as_str()).collect();
                outln!(
                    "{}: {} worst to best: {}; {kw}",
                    a.domain,
                    a.measure.label(),
                    order.join(" < ")
                )?;
            }
            outln!(
                "report written to {} ({} files)",
                files.html.display(),
                files.all.len()
            )?;
        }
        Command::Export {
            experiment,
            source,
            format,
            out,
        } => {
            let data = load_experiment(&source, experiment).await?;
            let lines = match &out {
                Some(path) => {
                    let f = std::fs::File::create(path)
                        .with_context(|| format!("cannot create {}", path.display()))?;
                    let mut w = std::io::BufWriter::new(f);
                    crate::report::export(&data, format, &mut w)
                        .with_context(|| format!("cannot write {}", path.display()))?
                }
                None => {
                    let stdout = std::io::stdout();
                    let mut w = std::io::BufWriter::new(stdout.lock());
                    crate::report::export(&data, format, &mut w).context("cannot write output")?
                }
            };
            if let Some(path) = &out {
                eprintln!("{lines} generations written to {}", path.display());
            }
        }
        Command::Replay {
            run,
            generation,
            genome,
            domain,
            method,
            profile,
            source,
            out,
        } => {
            let (json, domain, method, profile, title) = match (run, genome) {
                (Some(run), _) => {
                    let (json, d, m, p, g) =
                        stored_champion(&source, run, generation.unwrap_or(0)).await?;
                    (
                        json,
                        d,
                        m,
                        p,
                        format!("run {run}, generation {g}: champion"),
                    )
                }
                (None, Some(file)) => {
                    let json = std::fs::read_to_string(&file)
                        .with_context(|| format!("cannot read {}", file.display()))?;
                    let (d, m) = domain
                        .zip(method)
                        .context("--genome needs --domain and --method")?;
                    (
                        json,
                        d,
                        m,
                        profile.unwrap_or_default(),
                        format!("genome {}", file.display()),
                    )
                }
                (None, None) => bail!("give --run ID or --genome FILE"),
            };
            let g =
                common::genome::Genome::from_json(&json, &common::genome::GenomeLimits::default())
                    .map_err(|e| anyhow::anyhow!("genome: {e}"))?;
            let label = crate::report::replay::ReplayLabel {
                title: format!("{title} ({domain}, {method})"),
            };
            let (page, eval) = tokio::task::spawn_blocking(move || {
                crate::report::replay::replay_page(&g, domain, method, profile, &label)
            })
            .await?
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            std::fs::write(&out, page)
                .with_context(|| format!("cannot write {}", out.display()))?;
            outln!(
                "replay of fitness {} ({} robot-steps) written to {}",
                eval.fitness,
                eval.robot_steps,
                out.display()
            )?;
        }
        Command::BenchMaster {
            connections,
            slots,
            seconds,
            json,
        } => {
            let exe = std::env::current_exe().context("cannot find this executable")?;
            let b = crate::bench::run(&exe, connections, slots, seconds).await?;
            if json {
                outln!("{}", serde_json::to_string(&b)?)?;
            } else {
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
            }
        }
        Command::Stats { file } => {
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("cannot read {}", file.display()))?;
            let groups = crate::report::stats::parse_groups(&text)
                .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            outln!(
                "{}",
                serde_json::to_string_pretty(&crate::report::stats::analyse(&groups))?
            )?;
        }
        Command::Backup { db, out } => {
            if out.exists() {
                bail!(
                    "{} exists; the backup will not overwrite a file",
                    out.display()
                );
            }
            Store::backup(&db, &out)?;
            outln!("backed up {} to {}", db.display(), out.display())?;
        }
    }
    Ok(())
}

/// Resolves on SIGTERM or Ctrl-C.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .expect("SIGTERM handler");
        tokio::select! {
            _ = term.recv() => {}
            _ = tokio::signal::ctrl_c() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// One run's result in the standalone summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    /// Run id.
    pub run: u64,
    /// Domain.
    pub domain: Domain,
    /// Method.
    pub method: Method,
    /// Replicate.
    pub replicate: u32,
    /// Generations completed.
    pub generations: u32,
    /// Final champion fitness.
    pub champion_fitness: f64,
    /// Best champion fitness.
    pub best_fitness: f64,
    /// First generation whose champion reached the stop fitness.
    pub solved_at: Option<u32>,
    /// Champion modules and brains used at the end.
    pub champion_modules: u32,
    /// Brains the final champion used.
    pub champion_brains_used: u32,
    /// Evaluations.
    pub evaluations: u64,
}

async fn standalone(
    file: &Path,
    workers: usize,
    slots: usize,
    db: &Path,
    out: &Path,
) -> anyhow::Result<()> {
    if workers == 0 || slots == 0 {
        bail!("--local-workers and --slots must be at least 1");
    }
    let toml =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let spec =
        ExperimentSpec::parse(&toml).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    let opts = ServeOptions {
        db: db.to_path_buf(),
        token: None,
        tls: None,
        metrics: None,
        scheduler: SchedulerConfig::default(),
    };
    let master = tokio::task::spawn_blocking(move || Master::open(&opts)).await??;
    let listener = TcpListener::bind("127.0.0.1:0")
        .await
        .context("cannot bind a loopback port")?;
    let addr = listener.local_addr()?;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(serve(master, listener, None, async {
        let _ = stop_rx.await;
    }));
    let (wstop_tx, wstop_rx) = tokio::sync::watch::channel(false);
    let mut worker_tasks = Vec::new();
    for i in 0..workers {
        let opts = worker::connect::ConnectOptions {
            url: format!("http://{addr}"),
            slots,
            name: format!("local-{i}"),
            token: None,
            tls_ca: None,
            max_attempts: Some(50),
        };
        worker_tasks.push(tokio::spawn(worker::connect::run(opts, wstop_rx.clone())));
    }
    let client_args = ClientArgs {
        addr: format!("http://{addr}"),
        token_file: None,
        tls_ca: None,
    };
    let mut client = control_client(&client_args).await?;
    let started = Instant::now();
    let created = create_experiment(&mut client, toml).await?;
    let tty = std::io::stderr().is_terminal();
    let bars = MultiProgress::with_draw_target(if tty {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let style = ProgressStyle::with_template(
        "{prefix:<28} [{bar:24}] {pos:>5}/{len:<5} {msg} {per_sec:>10} ETA {eta:>4}",
    )
    .expect("valid template")
    .progress_chars("=> ");
    eprintln!(
        "experiment {} '{}': {} runs, {} local workers x {} slots, master on {addr}",
        created.experiment_id,
        spec.name,
        created.runs.len(),
        workers,
        slots
    );
    let mut watchers = Vec::new();
    for r in &created.runs {
        let (d, m) = names(r);
        let bar = bars.add(ProgressBar::new(r.generations as u64));
        bar.set_style(style.clone());
        bar.set_prefix(format!("run {} {d}/{m}#{}", r.run_id, r.replicate));
        let mut c = client.clone();
        let (id, total, stop_at) = (r.run_id, r.generations, spec.stop_at_fitness);
        let label = format!("run {id} {d}/{m}#{}", r.replicate);
        watchers.push(tokio::spawn(async move {
            let mut stream = c
                .watch_run(v1::WatchRunRequest {
                    run_id: id,
                    from_generation: 1,
                })
                .await
                .map_err(status_error)?
                .into_inner();
            let mut solved = None;
            let mut last = None;
            let every = (total / 10).max(1);
            while let Some(g) = stream.message().await.map_err(status_error)? {
                if solved.is_none() && stop_at.is_some_and(|s| g.champion_fitness >= s) {
                    solved = Some(g.generation);
                }
                bar.set_position(g.generation as u64);
                bar.set_message(format!("best {:.4}", g.best_fitness));
                if !tty && (g.generation % every == 0 || g.state == v1::RunState::Done as i32) {
                    eprintln!(
                        "{label}: generation {}/{total}, champion {:.6}, best {:.6}, species {}",
                        g.generation, g.champion_fitness, g.best_fitness, g.species
                    );
                }
                last = Some(g);
            }
            bar.finish();
            Ok::<_, anyhow::Error>((id, last, solved))
        }));
    }
    let mut summaries = Vec::new();
    for (w, r) in watchers.into_iter().zip(&created.runs) {
        let (id, last, solved) = w.await??;
        let last = last.with_context(|| format!("run {id} ended without a generation"))?;
        let (d, m) = (
            proto::domain_from_wire(r.domain, "domain")?,
            proto::method_from_wire(r.method, "method")?,
        );
        summaries.push(RunSummary {
            run: id,
            domain: d,
            method: m,
            replicate: r.replicate,
            generations: last.generation,
            champion_fitness: last.champion_fitness,
            best_fitness: last.best_fitness,
            solved_at: solved,
            champion_modules: last.champion_modules,
            champion_brains_used: last.champion_brains_used,
            evaluations: last.evaluations,
        });
    }
    let secs = started.elapsed().as_secs_f64();
    let evaluations: u64 = summaries.iter().map(|s| s.evaluations).sum();
    let _ = wstop_tx.send(true);
    for t in worker_tasks {
        let _ = tokio::time::timeout(Duration::from_secs(10), t).await;
    }
    let _ = stop_tx.send(());
    let _ = tokio::time::timeout(Duration::from_secs(35), server).await;

    outln!(
        "\nexperiment {} '{}' done in {secs:.1}s: {evaluations} evaluations, {:.0} evaluations/s",
        created.experiment_id,
        spec.name,
        evaluations as f64 / secs
    )?;
    outln!(
        "{:>5} {:<12} {:<4} {:>3} {:>6} {:>10} {:>10} {:>8} {:>7} {:>6}",
        "run",
        "domain",
        "meth",
        "rep",
        "gens",
        "champion",
        "best",
        "solved@",
        "modules",
        "brains"
    )?;
    for s in &summaries {
        outln!(
            "{:>5} {:<12} {:<4} {:>3} {:>6} {:>10.6} {:>10.6} {:>8} {:>7} {:>6}",
            s.run,
            s.domain.as_str(),
            s.method.as_str(),
            s.replicate,
            s.generations,
            s.champion_fitness,
            s.best_fitness,
            s.solved_at.map_or("-".into(), |g| g.to_string()),
            s.champion_modules,
            s.champion_brains_used
        )?;
    }
    let dir = out.join(format!("experiment-{}", created.experiment_id));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let summary = serde_json::json!({
        "experiment_id": created.experiment_id,
        "name": spec.name,
        "seconds": secs,
        "evaluations": evaluations,
        "evaluations_per_second": evaluations as f64 / secs,
        "local_workers": workers,
        "slots": slots,
        "runs": summaries,
    });
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    outln!("summary written to {}", dir.join("summary.json").display())?;
    let (db, id, report_dir) = (db.to_path_buf(), created.experiment_id, dir.clone());
    let files = tokio::task::spawn_blocking(move || -> anyhow::Result<_> {
        let store = Store::open_existing(&db)?;
        let data = ExperimentData::from_store(&store, id)?;
        Ok(crate::report::write_report(&data, &report_dir)?)
    })
    .await??;
    outln!(
        "report written to {} (figures, tests, CSV and JSON)",
        files.html.display()
    )?;
    Ok(())
}
