//! What both binaries do the same way as processes: argument errors on one line, logging, shutdown signals, stdout that survives a closed pipe, exit codes.
//!
//! The binaries keep Rust's default of ignoring SIGPIPE, because a serving
//! master or a connected worker writes to sockets with `writev`, which raises
//! SIGPIPE when the peer has gone: with the signal's default disposition that
//! kills the process (a master died that way when a test client hung up
//! mid-message). Writing to a closed stdout then gives an `io::Error` of kind
//! `BrokenPipe`; [`outln!`](crate::outln) and [`out!`](crate::out) return
//! it, and [`exit_code`] ends the command quietly on it (`master status |
//! head`).

use std::fmt::Display;
use std::process::ExitCode;

/// Log output format (`--log-format`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Text,
    /// One JSON object per line.
    Json,
}

/// Sets up logging to stderr: the `RUST_LOG` filter, else `default`; text or JSON.
pub fn init_logging(format: LogFormat, default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    // Colours only on a terminal: logs redirected to a file (a Slurm job's
    // output, a container's log, `2> master.log`) stay plain text that grep
    // and log shippers read.
    use std::io::IsTerminal;
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    // A second call (tests, the standalone mode) keeps the first subscriber.
    let _ = match format {
        LogFormat::Text => b.try_init(),
        LogFormat::Json => b.json().try_init(),
    };
}

/// Resolves on SIGTERM (Unix) or Ctrl-C.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = tokio::signal::ctrl_c() => {}
                }
            }
            Err(e) => {
                tracing::warn!(error = %e, "no SIGTERM handler; only Ctrl-C stops this process");
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Parses the command line. `--help` and `--version` print and give
/// `Err(SUCCESS)`; a bad argument prints clap's message on one line
/// (without the usage block) and gives `Err(2)`.
pub fn parse_args<P: clap::Parser>() -> Result<P, ExitCode> {
    P::try_parse().map_err(|e| {
        if e.use_stderr() {
            eprintln!("{}", one_line(&e.render().to_string()));
            ExitCode::from(2)
        } else {
            let _ = e.print();
            ExitCode::SUCCESS
        }
    })
}

/// Clap's message without the usage block, on one line.
pub fn one_line(text: &str) -> String {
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

/// Turns transparent huge pages off for this process, as its first step
/// (Linux; elsewhere it does nothing). mimalloc asks the kernel for huge
/// pages on its arenas (`madvise(MADV_HUGEPAGE)`, which a kernel in the
/// common `madvise` mode grants) and returns memory freed a second earlier
/// (`MADV_DONTNEED`); the next allocation there faults in a fresh 2 MiB page
/// that the kernel initialises whole. On the master that was 5-14% of its
/// CPU samples (`docs/performance.md` section 3, fourteenth round). mimalloc's
/// own switch (`MIMALLOC_ALLOW_THP=0`) is read as the allocator starts,
/// before `main`, so this sets the flag that switch sets
/// (`PR_SET_THP_DISABLE`). The kernel checks it at each fault, so memory
/// mapped before the call gets small pages from then on too, and children
/// inherit it. Results never depend on it.
///
/// An error (a sandbox that refuses `prctl`) leaves huge pages as they
/// were, which is only slower; the binaries ignore it.
pub fn disable_transparent_huge_pages() -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    rustix::thread::disable_transparent_huge_pages(true)?;
    Ok(())
}

/// The exit code of a command's result: success, or success when the error
/// is a closed stdout, or the error's chain on one line of stderr and 1.
pub fn exit_code<E>(result: Result<(), E>) -> ExitCode
where
    E: AsRef<dyn std::error::Error + 'static> + Display,
{
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(e.as_ref()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `println!` that returns the write error instead of panicking.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        writeln!(::std::io::stdout().lock(), $($arg)*)
    }};
}

/// `print!` that returns the write error instead of panicking.
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        write!(::std::io::stdout().lock(), $($arg)*)
    }};
}

/// Whether an error, or any error in its source chain, is a closed pipe.
pub fn is_broken_pipe(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut next = Some(e);
    while let Some(e) = next {
        if e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
        {
            return true;
        }
        next = e.source();
    }
    false
}
