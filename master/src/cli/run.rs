//! `master run`: the standalone mode with progress bars, a summary table, `summary.json` and the report.

use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::Context;
use common::{Domain, Method};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use master::client::{self, ClientError, ControlClient};
use master::experiment::ExperimentSpec;
use master::report::data::ExperimentData;
use master::standalone::{Standalone, StandaloneOptions};
use master::store::Store;
use master::wire::stats_from_wire;
use proto::outln;
use proto::process::{LogFormat, init_logging};
use proto::v1;

use super::args::RunArgs;
use super::client::names;

/// One run's outcome in the standalone summary (`summary.json`): its last
/// generation's statistics, when it first reached the stop fitness, and
/// the run's total evaluations.
#[derive(Debug, Clone, serde::Serialize)]
struct RunSummary {
    /// Run id.
    run: u64,
    /// Domain.
    domain: Domain,
    /// Method.
    method: Method,
    /// Replicate.
    replicate: u32,
    /// Generations completed.
    generations: u32,
    /// Final champion fitness.
    champion_fitness: f64,
    /// Best champion fitness.
    best_fitness: f64,
    /// First generation whose champion reached the stop fitness.
    solved_at: Option<u32>,
    /// Modules the final champion owns.
    champion_modules: u32,
    /// Brains the final champion used.
    champion_brains_used: u32,
    /// Evaluations of the whole run (generation 0 included).
    evaluations: u64,
}

/// Runs an experiment file on a loopback master with local workers.
pub(super) async fn run(a: RunArgs, log: LogFormat) -> anyhow::Result<()> {
    init_logging(log, "warn");
    let file = &a.file;
    let toml =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let spec =
        ExperimentSpec::parse(&toml).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    let opts = StandaloneOptions {
        db: a.db.clone(),
        workers: a.local_workers,
        slots: a.slots,
        live: a.live,
    };
    let system = Standalone::start(&opts).await?;
    let mut client = client::connect(system.target()).await?;
    let started = Instant::now();
    let created = client::create_experiment(&mut client, toml).await?;
    if let Some(live) = a.live {
        eprintln!("live page on http://{live}/");
    }
    eprintln!(
        "experiment {} '{}': {} runs, {} local workers x {} slots, master on {}",
        created.experiment_id,
        spec.name,
        created.runs.len(),
        a.local_workers,
        a.slots,
        system.addr()
    );
    let summaries = follow(&client, &created.runs, spec.stop_at_fitness).await?;
    let secs = started.elapsed().as_secs_f64();
    system.shutdown().await;

    let evaluations: u64 = summaries.iter().map(|s| s.evaluations).sum();
    outln!(
        "\nexperiment {} '{}' done in {secs:.1}s: {evaluations} evaluations, {:.0} evaluations/s",
        created.experiment_id,
        spec.name,
        evaluations as f64 / secs
    )?;
    print_summaries(&summaries)?;
    let dir = a.out.join(format!("experiment-{}", created.experiment_id));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let summary = serde_json::json!({
        "experiment_id": created.experiment_id,
        "name": spec.name,
        "seconds": secs,
        "evaluations": evaluations,
        "evaluations_per_second": evaluations as f64 / secs,
        "local_workers": a.local_workers,
        "slots": a.slots,
        "runs": summaries,
    });
    let path = dir.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    outln!("summary written to {}", path.display())?;
    let (db, id) = (a.db.clone(), created.experiment_id);
    let files = tokio::task::spawn_blocking(move || -> anyhow::Result<_> {
        let store = Store::open_existing(&db)?;
        let data = ExperimentData::from_store(&store, id)?;
        Ok(master::report::write_report(
            &data,
            &dir,
            &master::report::ReportOptions::default(),
        )?)
    })
    .await??;
    outln!(
        "report written to {} (figures, tests, CSV and JSON)",
        files.html.display()
    )?;
    Ok(())
}

/// Watches every run to its end, with a progress bar each on a terminal
/// (a line every tenth of the run otherwise), and summarises each.
async fn follow(
    client: &ControlClient,
    runs: &[v1::RunSpec],
    stop_at: Option<f64>,
) -> anyhow::Result<Vec<RunSummary>> {
    let tty = std::io::stderr().is_terminal();
    let bars = MultiProgress::with_draw_target(if tty {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let style = ProgressStyle::with_template(
        "{prefix:<28} [{bar:24}] {pos:>5}/{len:<5} {msg} {rate:>10} ETA {eta:>4}",
    )
    .context("progress template")?
    .with_key(
        "rate",
        |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = w.write_str(&rate(s.per_sec(), "gen/s"));
        },
    )
    .progress_chars("=> ");
    // The whole experiment: generations of every run, and evaluations/s
    // since the start (generation 0's evaluations are not in the summaries
    // the watchers see, so the rate counts generations 1 onwards).
    let progress = Progress {
        started: Instant::now(),
        evaluations: Arc::new(AtomicU64::new(0)),
    };
    let total = bars.add(ProgressBar::new(
        runs.iter().map(|r| u64::from(r.generations)).sum(),
    ));
    total.set_style(
        ProgressStyle::with_template(
            "{prefix:<28} [{bar:24}] {pos:>5}/{len:<5} {msg} ETA {eta:>4}",
        )
        .context("progress template")?
        .progress_chars("=> "),
    );
    total.set_prefix(format!("experiment, {} runs", runs.len()));
    let mut watchers = Vec::new();
    for r in runs {
        let (d, m) = names(r);
        let label = format!("run {} {d}/{m}#{}", r.run_id, r.replicate);
        let bar = bars.add(ProgressBar::new(r.generations as u64));
        bar.set_style(style.clone());
        bar.set_prefix(label.clone());
        let (mut c, spec) = (client.clone(), *r);
        let (total, progress) = (total.clone(), progress.clone());
        watchers.push(tokio::spawn(async move {
            let view = View {
                bar: &bar,
                total: &total,
                progress: &progress,
                tty,
                label: &label,
            };
            watch_one(&mut c, &spec, stop_at, &view).await
        }));
    }
    let mut summaries = Vec::new();
    for w in watchers {
        summaries.push(w.await??);
    }
    total.finish();
    Ok(summaries)
}

/// The experiment-wide counters the watchers share.
#[derive(Debug, Clone)]
struct Progress {
    started: Instant,
    evaluations: Arc<AtomicU64>,
}

impl Progress {
    /// Counts a generation's evaluations; returns the experiment's
    /// evaluations/s so far, formatted.
    fn add(&self, evaluations: u64) -> String {
        let n = self.evaluations.fetch_add(evaluations, Ordering::Relaxed) + evaluations;
        rate(n as f64 / self.started.elapsed().as_secs_f64(), "eval/s")
    }
}

/// Where one watcher shows its run.
struct View<'a> {
    bar: &'a ProgressBar,
    total: &'a ProgressBar,
    progress: &'a Progress,
    tty: bool,
    label: &'a str,
}

/// A rate for people: three significant digits at most, thousands
/// separated (`0.25 gen/s`, `1.4 gen/s`, `12 gen/s`, `43,316 eval/s`);
/// `-` before there is one.
fn rate(per_sec: f64, unit: &str) -> String {
    if !per_sec.is_finite() || per_sec <= 0.0 {
        return format!("- {unit}");
    }
    let digits = if per_sec < 1.0 {
        2
    } else if per_sec < 10.0 {
        1
    } else {
        0
    };
    let text = format!("{per_sec:.digits$}");
    let (int, frac) = text
        .split_once('.')
        .map_or((text.as_str(), None), |(i, f)| (i, Some(f)));
    let mut grouped = String::new();
    for (k, c) in int.chars().enumerate() {
        if k > 0 && (int.len() - k) % 3 == 0 {
            grouped.push(',');
        }
        grouped.push(c);
    }
    match frac {
        Some(f) => format!("{grouped}.{f} {unit}"),
        None => format!("{grouped} {unit}"),
    }
}

/// Follows one run to its end and summarises it.
async fn watch_one(
    c: &mut ControlClient,
    r: &v1::RunSpec,
    stop_at: Option<f64>,
    view: &View<'_>,
) -> anyhow::Result<RunSummary> {
    let (bar, tty, label) = (view.bar, view.tty, view.label);
    let (id, total) = (r.run_id, r.generations);
    let mut stream = client::watch_run(c, id, 1).await?;
    let mut solved = None;
    let mut last = None;
    let every = (total / 10).max(1);
    while let Some(g) = stream.message().await.map_err(ClientError::from)? {
        if solved.is_none() && stop_at.is_some_and(|s| g.champion_fitness >= s) {
            solved = Some(g.generation);
        }
        bar.set_position(g.generation as u64);
        bar.set_message(format!("best {:.4}", g.best_fitness));
        let experiment_rate = view.progress.add(g.evaluations);
        view.total.inc(1);
        view.total.set_message(experiment_rate.clone());
        if !tty && (g.generation % every == 0 || g.state == v1::RunState::Done as i32) {
            eprintln!(
                "{label}: generation {}/{total}, champion {:.6}, best {:.6}, species {}, experiment {experiment_rate}",
                g.generation, g.champion_fitness, g.best_fitness, g.species
            );
        }
        last = Some(g);
    }
    bar.finish();
    let last =
        stats_from_wire(&last.with_context(|| format!("run {id} ended without a generation"))?);
    // The run's own count: every evaluation, generation 0's included.
    let evaluations = client::run_status(c, id).await?.evaluations;
    Ok(RunSummary {
        run: id,
        domain: proto::domain_from_wire(r.domain, "domain")?,
        method: proto::method_from_wire(r.method, "method")?,
        replicate: r.replicate,
        generations: last.generation,
        champion_fitness: last.champion_fitness,
        best_fitness: last.best_fitness,
        solved_at: solved,
        champion_modules: last.champion_modules,
        champion_brains_used: last.champion_brains_used,
        evaluations,
    })
}

fn print_summaries(summaries: &[RunSummary]) -> std::io::Result<()> {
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
    for s in summaries {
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
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::rate;

    #[test]
    fn rates_read_as_people_write_them() {
        assert_eq!(rate(1.4392383477, "gen/s"), "1.4 gen/s");
        assert_eq!(rate(0.254, "gen/s"), "0.25 gen/s");
        assert_eq!(rate(12.49, "gen/s"), "12 gen/s");
        assert_eq!(rate(43316.2, "eval/s"), "43,316 eval/s");
        assert_eq!(rate(1234567.0, "eval/s"), "1,234,567 eval/s");
        assert_eq!(rate(999.6, "eval/s"), "1,000 eval/s");
        assert_eq!(rate(0.0, "gen/s"), "- gen/s");
        assert_eq!(rate(f64::NAN, "gen/s"), "- gen/s");
    }
}
