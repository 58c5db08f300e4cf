//! `master`: the MB-HyperNEAT evolution service and its client (see `master --help`).

mod cli;

use std::process::ExitCode;

use proto::process::{exit_code, parse_args};

fn main() -> ExitCode {
    let cli = match parse_args::<cli::Cli>() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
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
