//! The `master` command line, private to the binary: argument definitions in [`args`], one small file per group of commands, and the dispatch below.
//!
//! Everything a command does beyond parsing and printing lives in the
//! `master` library (service, client, source, standalone, report); the
//! compiler keeps the library from reaching into this module.

mod analysis;
mod args;
mod client;
mod run;
mod serve;
mod tools;

pub(crate) use args::Cli;
use args::Command;

/// Runs one command line.
pub(crate) async fn main(cli: Cli) -> anyhow::Result<()> {
    let log = cli.log_format;
    match cli.command {
        Command::Serve(a) => serve::serve(a, log).await,
        Command::Run(a) => run::run(a, log).await,
        Command::Submit(a) => client::submit(a).await,
        Command::Status { run, client } => client::status(run, &client).await,
        Command::Watch { run, client } => client::watch(run, &client).await,
        Command::Cancel { run, client } => client::cancel(run, &client).await,
        Command::Release { name, client } => client::release(&name, &client).await,
        Command::Resume { run, client } => client::resume(run, &client).await,
        Command::Workers { client } => client::workers(&client).await,
        Command::Health { client } => client::health(&client).await,
        Command::BenchMaster(a) => tools::bench_master(a).await,
        Command::Stats { file } => analysis::stats(&file),
        Command::Report(a) => analysis::report(a).await,
        Command::Export(a) => analysis::export(a).await,
        Command::Replay(a) => analysis::replay(a).await,
        Command::Backup { db, out } => tools::backup(&db, &out),
    }
}
