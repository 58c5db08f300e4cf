//! `worker`: evaluate genomes for a master, or by hand (`eval`, `bench`, `fingerprint`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use common::{Domain, Method, ProfileKind};
use proto::process::{LogFormat, exit_code, init_logging, parse_args, shutdown_signal};
use proto::transport::read_token;
use proto::{out, outln};

/// mimalloc instead of glibc's malloc: decoding builds each genome's CPPN,
/// query plan and brains from many small allocations, which took about 30%
/// of the decode's instructions with glibc's allocator (`docs/performance.md`
/// section 6). The episode loop allocates nothing, and allocation never
/// changes a result.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "worker",
    version,
    about = "MB-HyperNEAT worker: evaluates CPPN genomes"
)]
struct Cli {
    /// Log format (worker connect).
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate one genome JSON file and print the evaluation as JSON.
    Eval {
        /// Genome JSON file (the interchange form of docs/genome.md).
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
    // Before anything allocates much (see the function for why).
    let _ = proto::process::disable_transparent_huge_pages();
    match parse_args::<Cli>() {
        Ok(cli) => exit_code(run(cli)),
        Err(code) => code,
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    common::math::lanes::check_path_env().map_err(anyhow::Error::msg)?;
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
        } => {
            init_logging(cli.log_format, "info");
            let slots = slots
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let token = token_file.as_deref().map(read_token).transpose()?;
            // The kernel's host name first: $HOSTNAME is a shell variable
            // that launchers copy between machines (srun propagates the
            // batch node's environment, so every Slurm worker was named
            // after the first node).
            let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
                .ok()
                .map(|h| h.trim().to_string())
                .filter(|h| !h.is_empty())
                .or_else(|| std::env::var("HOSTNAME").ok())
                .unwrap_or_else(|| "worker".into());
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
                    shutdown_signal().await;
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
