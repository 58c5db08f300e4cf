//! `master`: the MB-HyperNEAT evolution service and its client (see `master --help`).

mod cli;

use std::process::ExitCode;

use proto::process::{exit_code, parse_args};

/// mimalloc instead of glibc's malloc: the master makes and drops many
/// small genomes per generation on several threads, and glibc's allocator
/// took about a fifth of its CPU (`docs/performance.md` section 3).
/// Allocation never changes a result.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    // Before anything allocates much (see the function for why).
    let _ = proto::process::disable_transparent_huge_pages();
    let cli = match parse_args::<cli::Cli>() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    if let Err(e) = common::math::lanes::check_path_env() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    exit_code(rt.block_on(cli::main(cli)))
}
