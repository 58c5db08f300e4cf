//! Evolves one run in-process and prints a line per generation.
//!
//! cargo run --release -p master --example evolve -- DOMAIN METHOD SEED GENERATIONS [STOP_AT] [PROFILE]

use common::{Domain, Method, ProfileKind};
use master::evolve::evolve;
use master::neat::config::NeatConfig;
use master::run::Run;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        a.len() >= 5,
        "usage: evolve DOMAIN METHOD SEED GENERATIONS [STOP_AT]"
    );
    let (domain, method): (Domain, Method) = (a[1].parse()?, a[2].parse()?);
    let (seed, gens): (u64, u32) = (a[3].parse()?, a[4].parse()?);
    let stop = a.get(5).map(|s| s.parse()).transpose()?;
    let profile: ProfileKind = a.get(6).map(|s| s.parse()).transpose()?.unwrap_or_default();
    let mut run = Run::new(
        domain,
        method,
        NeatConfig::paper(domain),
        Run::seed_for(seed, domain, method, 0),
    )?;
    let t = std::time::Instant::now();
    evolve(&mut run, profile, 2, gens, stop, |r| {
        println!(
            "gen {:4} champ {:.5} best {:.5} mean {:.5} species {:3} modules {} brains {} evals {} ({:.1}s)",
            r.stats.generation,
            r.stats.champion_fitness,
            r.stats.best_fitness,
            r.stats.mean_fitness,
            r.stats.species,
            r.stats.champion_modules,
            r.stats.champion_brains_used,
            r.stats.evaluations,
            t.elapsed().as_secs_f64()
        )
    })?;
    Ok(())
}
