//! `worker`: evaluate genomes for a master, or by hand (`eval`, `bench`, `fingerprint`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use common::{Domain, Method, ProfileKind};
use proto::{out, outln};

#[derive(Parser)]
#[command(
    name = "worker",
    version,
    about = "MB-HyperNEAT worker: evaluates CPPN genomes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate one genome JSON file and print the evaluation as JSON.
    Eval {
        /// Genome JSON file (the interchange form of docs/architecture).
        #[arg(long)]
        genome: PathBuf,
        /// team_patrol, lone_patrol, dual_task or two_rooms.
        #[arg(long)]
        domain: Domain,
        /// 1M, SPG, MT, 2M, 3M, MMP, MMR or MMD.
        #[arg(long)]
        method: Method,
        /// corrected (default) or original.
        #[arg(long, default_value = "corrected")]
        profile: ProfileKind,
        /// Also print every step's poses and acting brains.
        #[arg(long)]
        trajectory: bool,
    },
    /// Connect to a master and evaluate its leases until stopped (SIGTERM
    /// finishes the live leases first).
    Connect {
        /// The master's URL, e.g. http://127.0.0.1:50051 (https:// with --tls-ca).
        url: String,
        /// Genomes evaluated at once (default: the available cores).
        #[arg(long)]
        slots: Option<usize>,
        /// A name shown by `master workers` (default: host and process id).
        #[arg(long)]
        name: Option<String>,
        /// File holding the master's bearer token.
        #[arg(long)]
        token_file: Option<PathBuf>,
        /// CA certificate (PEM) to verify a TLS master.
        #[arg(long)]
        tls_ca: Option<PathBuf>,
        /// Log format: text or json.
        #[arg(long, default_value = "text")]
        log_format: String,
    },
    /// Print the evaluation fingerprint (a hash of fixed evaluations in both profiles).
    Fingerprint,
    /// Measure evaluation speed on deterministic sample genomes (one core).
    Bench {
        /// Domains, comma separated (default: all four).
        #[arg(long, value_delimiter = ',')]
        domain: Vec<Domain>,
        /// Methods, comma separated (default: 1M and 3M).
        #[arg(long, value_delimiter = ',')]
        method: Vec<Method>,
        /// Genomes per domain and method.
        #[arg(long, default_value_t = 200)]
        genomes: usize,
        /// Seed of the sample genomes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// corrected (default) or original.
        #[arg(long, default_value = "corrected")]
        profile: ProfileKind,
        /// Print JSON lines instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", one_line(&e.render().to_string()));
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // Output into a closed pipe (`| head`) ends the command quietly.
        Err(e) if proto::process::is_broken_pipe(e.as_ref()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Clap's message without the usage block, on one line.
fn one_line(text: &str) -> String {
    let msg: Vec<&str> = text
        .lines()
        .take_while(|l| !l.trim().is_empty() && !l.starts_with("Usage:"))
        .map(str::trim)
        .collect();
    if msg.is_empty() {
        "error: bad arguments (see --help)".into()
    } else {
        msg.join(" ")
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Eval {
            genome,
            domain,
            method,
            profile,
            trajectory,
        } => {
            let e = worker::eval::eval_file(&genome, domain, method, profile, trajectory)?;
            outln!(
                "{}",
                serde_json::to_string(&e).context("serialising the evaluation")?
            )?;
        }
        Command::Connect {
            url,
            slots,
            name,
            token_file,
            tls_ca,
            log_format,
        } => {
            let filter = tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
            let b = tracing_subscriber::fmt()
                .with_env_filter(filter)
                .with_writer(std::io::stderr);
            match log_format.as_str() {
                "json" => b.json().init(),
                "text" => b.init(),
                other => anyhow::bail!("--log-format must be text or json, not '{other}'"),
            }
            let slots = slots
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let token = match token_file {
                Some(p) => {
                    let t = std::fs::read_to_string(&p)
                        .with_context(|| format!("cannot read token file {}", p.display()))?;
                    let t = t.trim().to_string();
                    anyhow::ensure!(!t.is_empty(), "token file {} is empty", p.display());
                    Some(t)
                }
                None => None,
            };
            let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "worker".into());
            let opts = worker::connect::ConnectOptions {
                url,
                slots,
                name: name.unwrap_or_else(|| format!("{host}-{}", std::process::id())),
                token,
                tls_ca,
                max_attempts: None,
            };
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()?;
            rt.block_on(async move {
                let (tx, rx) = tokio::sync::watch::channel(false);
                tokio::spawn(async move {
                    let mut term =
                        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                            .expect("SIGTERM handler");
                    tokio::select! {
                        _ = term.recv() => {}
                        _ = tokio::signal::ctrl_c() => {}
                    }
                    let _ = tx.send(true);
                });
                worker::connect::run(opts, rx).await
            })?;
        }
        Command::Fingerprint => outln!("{}", common::fingerprint::fingerprint())?,
        Command::Bench {
            domain,
            method,
            genomes,
            seed,
            profile,
            json,
        } => {
            anyhow::ensure!(genomes > 0, "--genomes must be at least 1");
            let domains = if domain.is_empty() {
                Domain::ALL.to_vec()
            } else {
                domain
            };
            let methods = if method.is_empty() {
                vec![Method::OneModule, Method::ThreeModules]
            } else {
                method
            };
            let mut rows = Vec::new();
            for &d in &domains {
                for &m in &methods {
                    let row = worker::bench::bench(d, m, profile, genomes, seed);
                    if json {
                        outln!("{}", serde_json::to_string(&row)?)?;
                    }
                    rows.push(row);
                }
            }
            if !json {
                out!("{}", worker::bench::table(&rows))?;
            }
        }
    }
    Ok(())
}
