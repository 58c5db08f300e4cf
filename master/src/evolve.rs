//! In-process evolution without the network: evaluates a run's pending
//! genomes on local threads. Used by tests, examples and measurements; the
//! service evaluates on workers instead, with identical results.

use common::ProfileKind;
use common::evaluate::evaluate;

use crate::neat::population::EvalResult;
use crate::run::{GenerationRecord, Run, RunError};

/// Evaluates the run's pending genomes on `threads` threads, results in pending order.
pub fn evaluate_pending(run: &Run, profile: ProfileKind, threads: usize) -> Vec<EvalResult> {
    let pending = run.pending();
    let (domain, method) = (run.domain(), run.method());
    let eval = |g: &common::genome::Genome| {
        let e = evaluate(g, domain, method, profile, false)
            .expect("evolution only makes valid genomes");
        EvalResult {
            fitness: e.fitness,
            brain_steps: e.brain_steps.into(),
        }
    };
    let threads = threads.max(1).min(pending.len().max(1));
    let chunk = pending.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = pending
            .chunks(chunk)
            .map(|part| s.spawn(move || part.iter().map(|(_, g)| eval(g)).collect::<Vec<_>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("evaluation thread"))
            .collect()
    })
}

/// Runs until `generations` are done or the champion reaches `stop_at`;
/// calls `on_generation` with each record.
pub fn evolve(
    run: &mut Run,
    profile: ProfileKind,
    threads: usize,
    generations: u32,
    stop_at: Option<f64>,
    mut on_generation: impl FnMut(&GenerationRecord),
) -> Result<(), RunError> {
    while run.generation() < generations {
        let results = evaluate_pending(run, profile, threads);
        if let Some(r) = run.next_generation(results)? {
            on_generation(&r);
            if stop_at.is_some_and(|s| r.stats.champion_fitness >= s) {
                break;
            }
        }
    }
    Ok(())
}
