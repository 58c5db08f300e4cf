//! The paper's analysis of a stored experiment: `master report` (figures,
//! tables, CSV and JSON), `master export` (the full history) and the
//! statistics behind them.

pub mod analysis;
pub mod data;
pub mod html;
pub mod network;
pub mod plot;
pub mod replay;
pub mod stats;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use analysis::DomainAnalysis;
use data::ExperimentData;

use crate::run::RunState;

/// Why a report cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("{0}")]
    Plot(String),
    /// Nothing to report.
    #[error("experiment {0} has no completed generation yet: nothing to report")]
    Empty(u64),
}

fn write_file(path: &Path, text: &str) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// The files of a report, as written.
#[derive(Debug, Clone)]
pub struct ReportFiles {
    /// `report.html`.
    pub html: PathBuf,
    /// Every file written, the page included.
    pub all: Vec<PathBuf>,
    /// The analysis shown.
    pub domains: Vec<DomainAnalysis>,
}

/// What a report shows beyond its data.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReportOptions {
    /// The replicate whose species the species figure stacks, per method.
    pub species_replicate: u32,
}

/// One domain's figures, as SVG text.
#[derive(Debug, Clone)]
pub struct DomainFigures {
    /// Mean champion fitness per method (Figure 4's panel).
    pub fitness: String,
    /// Species count and sizes.
    pub species: String,
    /// Champion complexity.
    pub complexity: String,
}

/// Writes the report of an experiment into `out` (created if missing).
pub fn write_report(
    data: &ExperimentData,
    out: &Path,
    options: &ReportOptions,
) -> Result<ReportFiles, ReportError> {
    if data.runs.iter().all(|r| r.history.is_empty()) {
        return Err(ReportError::Empty(data.id));
    }
    std::fs::create_dir_all(out).map_err(|source| ReportError::Io {
        path: out.display().to_string(),
        source,
    })?;
    let domains = analysis::analyse(data, options.species_replicate);
    let mut all = Vec::new();
    let mut svgs = Vec::new();
    for a in &domains {
        let title = format!("{} ({} profile)", a.domain, data.profile);
        let figures = DomainFigures {
            fitness: plot::fitness_svg(a, &title).map_err(ReportError::Plot)?,
            species: plot::species_svg(a, a.domain.as_str()).map_err(ReportError::Plot)?,
            complexity: plot::complexity_svg(a, a.domain.as_str()).map_err(ReportError::Plot)?,
        };
        for (kind, svg) in [
            ("fitness", &figures.fitness),
            ("species", &figures.species),
            ("complexity", &figures.complexity),
        ] {
            let path = out.join(format!("{kind}_{}.svg", a.domain));
            write_file(&path, svg)?;
            all.push(path);
        }
        svgs.push(figures);
    }
    let mut files = vec![
        ("curves.csv", curves_csv(&domains)),
        ("complexity.csv", complexity_csv(&domains)),
        ("species.csv", species_csv(&domains)),
        ("runs.csv", runs_csv(&domains)),
        ("methods.csv", methods_csv(&domains)),
        ("tests.csv", tests_csv(&domains)),
    ];
    let json = serde_json::json!({
        "experiment": {
            "id": data.id, "name": data.name, "seed": data.seed,
            "profile": data.profile, "stop_at_fitness": data.stop_at_fitness,
            "runs": data.runs.len(),
            "runs_done": data.runs.iter().filter(|r| r.state == RunState::Done).count(),
        },
        "domains": domains,
    });
    files.push((
        "report.json",
        serde_json::to_string_pretty(&json).expect("analysis serialises"),
    ));
    files.push(("report.html", html::page(data, &domains, &svgs)));
    for (name, text) in files {
        let path = out.join(name);
        write_file(&path, &text)?;
        all.push(path);
    }
    Ok(ReportFiles {
        html: out.join("report.html"),
        all,
        domains,
    })
}

// The CSV files hold numbers and fixed identifiers (domain, method and
// state names) only, none of which needs quoting: written directly.

fn curves_csv(domains: &[DomainAnalysis]) -> String {
    let mut s = String::from("domain,method,generation,n,mean,ci_low,ci_high\n");
    for a in domains {
        for c in &a.curves {
            for p in &c.points {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{}",
                    a.domain, c.method, p.generation, p.n, p.mean, p.low, p.high
                );
            }
        }
    }
    s
}

fn complexity_csv(domains: &[DomainAnalysis]) -> String {
    let mut s =
        String::from("domain,method,generation,n,species,cppn_neurons,cppn_links,modules\n");
    for a in domains {
        for (((sp, ne), li), mo) in a
            .species
            .iter()
            .zip(&a.neurons)
            .zip(&a.links)
            .zip(&a.modules)
        {
            for (((p, q), r), t) in sp
                .points
                .iter()
                .zip(&ne.points)
                .zip(&li.points)
                .zip(&mo.points)
            {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{},{}",
                    a.domain, sp.method, p.generation, p.n, p.mean, q.mean, r.mean, t.mean
                );
            }
        }
    }
    s
}

fn species_csv(domains: &[DomainAnalysis]) -> String {
    let mut s = String::from("domain,method,run,replicate,generation,species_id,size\n");
    for a in domains {
        for r in &a.species_runs {
            for (g, sizes) in &r.generations {
                for x in sizes {
                    let _ = writeln!(
                        s,
                        "{},{},{},{},{g},{},{}",
                        a.domain, r.method, r.run, r.replicate, x.id, x.size
                    );
                }
            }
        }
    }
    s
}

fn runs_csv(domains: &[DomainAnalysis]) -> String {
    let mut s = String::from(
        "domain,method,run,replicate,state,generations,measure,value,champion_generation,modules,brains_used,brains_used_5pct\n",
    );
    for a in domains {
        let measure = serde_json::to_value(a.measure).expect("measure serialises");
        let measure = measure.as_str().unwrap_or("");
        for r in &a.runs {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{measure},{},{},{},{},{}",
                a.domain,
                r.method,
                r.run,
                r.replicate,
                r.state,
                r.generations,
                r.value,
                r.champion_generation,
                r.modules,
                r.brains_used,
                r.brains_used_5pct
            );
        }
    }
    s
}

fn methods_csv(domains: &[DomainAnalysis]) -> String {
    let mut s = String::from(
        "domain,rank_worst_first,method,runs,done,mean,median,solved,mean_modules,mean_brains_used,mean_brains_used_5pct,max_brains_used_5pct\n",
    );
    for a in domains {
        for (i, m) in a.methods.iter().enumerate() {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{}",
                a.domain,
                i + 1,
                m.method,
                m.runs,
                m.done,
                m.mean,
                m.median,
                m.solved.map_or(String::new(), |n| n.to_string()),
                m.mean_modules,
                m.mean_brains_used,
                m.mean_brains_used_5pct,
                m.max_brains_used_5pct
            );
        }
    }
    s
}

fn tests_csv(domains: &[DomainAnalysis]) -> String {
    let mut s = String::from("domain,test,row,column,statistic,df,p,p_bonferroni,exact\n");
    for a in domains {
        if let Some(kw) = &a.kruskal_wallis {
            let _ = writeln!(
                s,
                "{},kruskal_wallis,,,{},{},{},,",
                a.domain, kw.h, kw.df, kw.p
            );
        }
        for p in &a.pairs {
            let _ = writeln!(
                s,
                "{},mann_whitney,{},{},{},,{},{},{}",
                a.domain, p.row, p.column, p.u, p.p, p.p_bonferroni, p.exact
            );
        }
    }
    s
}

/// Export formats of the full history.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// One header line, then one line per generation of every run.
    Csv,
    /// One JSON object per generation of every run.
    Jsonl,
}

/// Every generation of every run, in run then generation order.
pub fn export(
    data: &ExperimentData,
    format: ExportFormat,
    out: &mut dyn std::io::Write,
) -> std::io::Result<u64> {
    let mut lines = 0;
    if format == ExportFormat::Csv {
        writeln!(
            out,
            "experiment,run,domain,method,replicate,generation,champion_fitness,best_fitness,mean_fitness,species,champion_modules,champion_brains_used,evaluations,champion_neurons,champion_links"
        )?;
    }
    for r in &data.runs {
        for g in &r.history {
            match format {
                ExportFormat::Csv => writeln!(
                    out,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    data.id,
                    r.id,
                    r.domain,
                    r.method,
                    r.replicate,
                    g.generation,
                    g.champion_fitness,
                    g.best_fitness,
                    g.mean_fitness,
                    g.species,
                    g.champion_modules,
                    g.champion_brains_used,
                    g.evaluations,
                    g.champion_neurons,
                    g.champion_links
                )?,
                ExportFormat::Jsonl => {
                    let mut v = serde_json::to_value(g).expect("generation serialises");
                    if let Some(o) = v.as_object_mut() {
                        o.insert("experiment".into(), data.id.into());
                        o.insert("run".into(), r.id.into());
                        o.insert("domain".into(), r.domain.as_str().into());
                        o.insert("method".into(), r.method.as_str().into());
                        o.insert("replicate".into(), r.replicate.into());
                    }
                    writeln!(out, "{v}")?;
                }
            }
            lines += 1;
        }
    }
    out.flush()?;
    Ok(lines)
}
