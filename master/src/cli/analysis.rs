//! The analysis commands: `report`, `export`, `replay` and `stats`.

use std::path::Path;

use anyhow::{Context, bail};
use master::report::replay::{ReplayLabel, replay_page};
use proto::outln;

use super::args::{ExportArgs, ReplayArgs, ReportArgs};

/// Writes an experiment's report and prints each domain's verdict.
pub(super) async fn report(a: ReportArgs) -> anyhow::Result<()> {
    let data = a.source.source()?.experiment(a.experiment).await?;
    let out = a.out;
    let options = master::report::ReportOptions {
        species_replicate: a.species_replicate,
    };
    let files =
        tokio::task::spawn_blocking(move || master::report::write_report(&data, &out, &options))
            .await??;
    for d in &files.domains {
        let kw = d.kruskal_wallis.map_or("-".into(), |k| {
            format!("Kruskal-Wallis H = {:.3}, p = {:.3e}", k.h, k.p)
        });
        let order: Vec<&str> = d.order.iter().map(|m| m.as_str()).collect();
        outln!(
            "{}: {} worst to best: {}; {kw}",
            d.domain,
            d.measure.label(),
            order.join(" < ")
        )?;
    }
    outln!(
        "report written to {} ({} files)",
        files.html.display(),
        files.all.len()
    )?;
    Ok(())
}

/// Writes an experiment's full history as CSV or JSON lines.
pub(super) async fn export(a: ExportArgs) -> anyhow::Result<()> {
    let data = a.source.source()?.experiment(a.experiment).await?;
    match &a.out {
        Some(path) => {
            let f = std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?;
            let mut w = std::io::BufWriter::new(f);
            let lines = master::report::export(&data, a.format, &mut w)
                .with_context(|| format!("cannot write {}", path.display()))?;
            eprintln!("{lines} generations written to {}", path.display());
        }
        None => {
            let stdout = std::io::stdout();
            let mut w = std::io::BufWriter::new(stdout.lock());
            master::report::export(&data, a.format, &mut w).context("cannot write output")?;
        }
    }
    Ok(())
}

/// Writes the replay page of a stored champion or of a genome file.
pub(super) async fn replay(a: ReplayArgs) -> anyhow::Result<()> {
    let (genome, domain, method, profile, title) = match (a.run, &a.genome) {
        (Some(run), _) => {
            let c = a
                .source
                .source()?
                .champion(run, a.generation.unwrap_or(0))
                .await?;
            let title = format!("run {run}, generation {}: champion", c.generation);
            (c.genome, c.domain, c.method, c.profile, title)
        }
        (None, Some(file)) => {
            let json = std::fs::read_to_string(file)
                .with_context(|| format!("cannot read {}", file.display()))?;
            let genome =
                common::genome::Genome::from_json(&json, &common::genome::GenomeLimits::default())
                    .map_err(|e| anyhow::anyhow!("genome: {e}"))?;
            let (d, m) = a
                .domain
                .zip(a.method)
                .context("--genome needs --domain and --method")?;
            let title = format!("genome {}", file.display());
            (genome, d, m, a.profile.unwrap_or_default(), title)
        }
        (None, None) => bail!("give --run ID or --genome FILE"),
    };
    let label = ReplayLabel {
        title: format!("{title} ({domain}, {method})"),
    };
    let replay =
        tokio::task::spawn_blocking(move || replay_page(&genome, domain, method, profile, &label))
            .await?
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    let eval = &replay.evaluation;
    if let Some(out) = &a.out {
        std::fs::write(out, &replay.page)
            .with_context(|| format!("cannot write {}", out.display()))?;
        outln!(
            "replay of fitness {} ({} robot-steps) written to {}",
            eval.fitness,
            eval.robot_steps,
            out.display()
        )?;
    }
    if let Some(dir) = &a.svg {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let files = replay.drawings();
        for (name, svg) in &files {
            let path = dir.join(name);
            std::fs::write(&path, svg)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        outln!(
            "{} network drawings (the CPPN and every brain) written to {}",
            files.len(),
            dir.display()
        )?;
    }
    Ok(())
}

/// The paper's tests on a CSV of group,value, printed as JSON.
pub(super) fn stats(file: &Path) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let groups = master::report::stats::parse_groups(&text)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    outln!(
        "{}",
        serde_json::to_string_pretty(&master::report::stats::analyse(&groups))?
    )?;
    Ok(())
}
