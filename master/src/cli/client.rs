//! The client commands: `submit`, `status`, `watch`, `cancel`, `resume`, `workers`, `health`.

use anyhow::{Context, bail};
use master::client::{self, ControlClient};
use master::experiment::ExperimentSpec;
use master::wire::{run_spec_to_wire, run_state_from_wire};
use proto::v1;
use proto::{out, outln};

use super::args::{ClientArgs, SubmitArgs};

/// Connects to the master the arguments name.
async fn connect(c: &ClientArgs) -> anyhow::Result<ControlClient> {
    Ok(client::connect(&c.target()?).await?)
}

/// A run's domain and method names ("?" for a value this build does not know).
pub(super) fn names(spec: &v1::RunSpec) -> (String, String) {
    let d = proto::domain_from_wire(spec.domain, "domain").map_or("?".into(), |d| d.to_string());
    let m = proto::method_from_wire(spec.method, "method").map_or("?".into(), |m| m.to_string());
    (d, m)
}

/// A run state's name ("?" for a value this build does not know).
fn state_name(state: i32) -> &'static str {
    run_state_from_wire(state, "state").map_or("?", |s| s.as_str())
}

/// Validates and submits an experiment, or with `--dry-run` only plans it here.
pub(super) async fn submit(a: SubmitArgs) -> anyhow::Result<()> {
    let file = &a.file;
    let toml =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let runs: Vec<v1::RunSpec> = if a.dry_run {
        // Validated and planned here: no master needed.
        let spec =
            ExperimentSpec::parse(&toml).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        let plans = spec
            .plan()
            .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        outln!("{} runs would be created:", plans.len())?;
        plans.iter().map(|p| run_spec_to_wire(0, p)).collect()
    } else {
        let r = client::create_experiment(&mut connect(&a.client).await?, toml).await?;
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
    Ok(())
}

/// Prints every run, or one.
pub(super) async fn status(run: Option<u64>, c: &ClientArgs) -> anyhow::Result<()> {
    let mut c = connect(c).await?;
    let runs = match run {
        Some(id) => vec![client::run_status(&mut c, id).await?],
        None => {
            c.list_runs(v1::ListRunsRequest::default())
                .await
                .map_err(client::ClientError::from)?
                .into_inner()
                .runs
        }
    };
    out!("{}", status_table(&runs))?;
    Ok(())
}

/// Prints one line per generation of a run, to its end.
pub(super) async fn watch(run: u64, c: &ClientArgs) -> anyhow::Result<()> {
    let mut c = connect(c).await?;
    let mut s = client::watch_run(&mut c, run, 1).await?;
    while let Some(g) = s.message().await.map_err(client::ClientError::from)? {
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
    Ok(())
}

/// Cancels a run and prints its status.
pub(super) async fn cancel(run: u64, c: &ClientArgs) -> anyhow::Result<()> {
    let mut c = connect(c).await?;
    let status = c.cancel_run(v1::CancelRunRequest { run_id: run }).await;
    print_status(status)
}

/// Resumes a paused or cancelled run and prints its status.
pub(super) async fn resume(run: u64, c: &ClientArgs) -> anyhow::Result<()> {
    let mut c = connect(c).await?;
    let status = c.resume_run(v1::ResumeRunRequest { run_id: run }).await;
    print_status(status)
}

/// Prints the run status a mutating call answered with.
fn print_status(
    answer: Result<tonic::Response<v1::RunStatus>, tonic::Status>,
) -> anyhow::Result<()> {
    let status = answer.map_err(client::ClientError::from)?.into_inner();
    out!("{}", status_table(&[status]))?;
    Ok(())
}

/// Lets a quarantined worker name have work again.
pub(super) async fn release(name: &str, c: &ClientArgs) -> anyhow::Result<()> {
    let released = connect(c)
        .await?
        .release_worker(v1::ReleaseWorkerRequest { name: name.into() })
        .await
        .map_err(client::ClientError::from)?
        .into_inner()
        .released;
    if !released {
        anyhow::bail!("worker {name:?} is not quarantined (`master workers` lists those that are)");
    }
    outln!("worker {name:?} released: it gets work again")?;
    Ok(())
}

/// Lists the connected workers, then the quarantined names.
pub(super) async fn workers(c: &ClientArgs) -> anyhow::Result<()> {
    let answer = connect(c)
        .await?
        .list_workers(v1::ListWorkersRequest {})
        .await
        .map_err(client::ClientError::from)?
        .into_inner();
    let (workers, quarantined) = (answer.workers, answer.quarantined);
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
    for q in quarantined {
        outln!(
            "quarantined: {} ({}); `master release {}` lets it work again",
            q.name,
            q.reason,
            q.name
        )?;
    }
    Ok(())
}

/// Exits 0 when the master's health service says it is serving.
pub(super) async fn health(c: &ClientArgs) -> anyhow::Result<()> {
    if !client::is_serving(&c.target()?).await? {
        bail!("master is not serving");
    }
    outln!("serving")?;
    Ok(())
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
        for x in &r.suspect {
            let state = if x.released_unix_ms == 0 {
                "quarantined"
            } else {
                "quarantined, since released,"
            };
            s += &format!(
                "      suspect: {} evaluations by {state} worker {} in generations {} ({})\n",
                x.evaluations,
                x.worker,
                ranges(&x.generations),
                x.reason
            );
        }
    }
    s
}

/// Ascending numbers written as ranges: `0-3, 5, 7-8`.
fn ranges(xs: &[u32]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < xs.len() {
        let mut j = i;
        while j + 1 < xs.len() && xs[j + 1] == xs[j] + 1 {
            j += 1;
        }
        out.push(if j == i {
            xs[i].to_string()
        } else {
            format!("{}-{}", xs[i], xs[j])
        });
        i = j + 1;
    }
    out.join(", ")
}

#[cfg(test)]
mod tests {
    use super::ranges;

    #[test]
    fn generations_read_as_ranges() {
        assert_eq!(ranges(&[]), "");
        assert_eq!(ranges(&[4]), "4");
        assert_eq!(ranges(&[0, 1, 2, 3, 5, 7, 8]), "0-3, 5, 7-8");
        assert_eq!(ranges(&[1, 3, 5]), "1, 3, 5");
    }
}
