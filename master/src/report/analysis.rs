//! The numbers of the paper's analysis for one experiment: fitness curves
//! with 95% confidence bands (Figure 4), the per-domain Kruskal-Wallis and
//! Bonferroni-corrected pairwise Mann-Whitney tests (Table I), and the
//! brains-used analysis (`docs/spec/evolution.md` section 6).

use common::{Domain, Method};
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

use super::data::{ExperimentData, RunData};
use super::stats::{self, KruskalWallis};
use crate::run::{GenerationStats, RunState, SpeciesSize};

/// The dual task's maximum fitness; the paper compares the generations
/// needed to reach it (`docs/spec/evolution.md` section 6).
pub const DUAL_TASK_SOLVED: f64 = 1.0;
/// Confidence level of the figures' bands (`docs/spec/evolution.md` section 6).
pub const CONFIDENCE: f64 = 0.95;
/// Significance marks of Table I: bold below this...
pub const STRONG: f64 = 0.01;
/// ...and italic below this (`paper`, Table I caption).
pub const WEAK: f64 = 0.05;
/// A brain counts as "used" in the stricter analysis when it acted in at
/// least this share of the champion's robot-steps (issue 5).
pub const USE_SHARE: f64 = 0.05;
/// Fewest runs for which a figure draws a confidence band: with two runs
/// the 95% Student-t factor is 12.7 and the band says nothing, so below
/// three runs the figures draw the mean alone and say so.
pub const MIN_BAND_RUNS: usize = 3;

/// The range a domain's fitness lives in: every fitness is at least the
/// evaluation's floor 1e-7 (`docs/spec/domains.md` section 1); the dual
/// task and two rooms score at most 1 (sections 3a, 3b); the patrol
/// domains have no fixed maximum (section 2: practical maxima about 65
/// and 6000).
pub fn fitness_range(domain: Domain) -> (f64, Option<f64>) {
    match domain {
        Domain::DualTask | Domain::TwoRooms => (0.0, Some(1.0)),
        Domain::TeamPatrol | Domain::LonePatrol => (0.0, None),
    }
}

/// The fitness a run has "solved" its domain at: the experiment's stop
/// fitness if it has one, else the maximum of a domain that scores at most
/// 1 (dual task, two rooms). The patrol domains have no maximum, so without
/// a stop fitness nothing counts as solved there (`None`).
pub fn solved_goal(domain: Domain, stop_at_fitness: Option<f64>) -> Option<f64> {
    stop_at_fitness.or(fitness_range(domain).1)
}

/// One method's curve in one domain.
#[derive(Debug, Clone, Serialize)]
pub struct Curve {
    /// Method.
    pub method: Method,
    /// Per generation from 1 that every run of the method has reached (a
    /// finished run keeps its final value): runs, mean, band low, band high.
    pub points: Vec<CurvePoint>,
}

/// One generation of a curve.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CurvePoint {
    /// Generation.
    pub generation: u32,
    /// Runs with a value at this generation.
    pub n: usize,
    /// Mean champion fitness.
    pub mean: f64,
    /// Lower end of the 95% Student-t band (the mean when n < 2).
    pub low: f64,
    /// Upper end.
    pub high: f64,
}

/// What is compared at the end of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Measure {
    /// The final generation's champion fitness (higher is better).
    FinalChampionFitness,
    /// Generations until a champion reached fitness 1; a run that never
    /// does counts as its generation limit (lower is better).
    GenerationsToSolve,
}

impl Measure {
    /// The measure the paper uses for a domain.
    pub fn of(domain: Domain) -> Measure {
        match domain {
            Domain::DualTask => Measure::GenerationsToSolve,
            _ => Measure::FinalChampionFitness,
        }
    }

    /// Short label.
    pub fn label(self) -> &'static str {
        match self {
            Measure::FinalChampionFitness => "final champion fitness",
            Measure::GenerationsToSolve => "generations to reach fitness 1",
        }
    }

    /// Whether a larger value is better.
    pub fn higher_is_better(self) -> bool {
        self == Measure::FinalChampionFitness
    }

    /// The measure of one run with at least one generation.
    pub fn value(self, run: &RunData) -> Option<f64> {
        let last = run.history.last()?;
        Some(match self {
            Measure::FinalChampionFitness => last.champion_fitness,
            Measure::GenerationsToSolve => run
                .history
                .iter()
                .find(|g| g.champion_fitness >= DUAL_TASK_SOLVED)
                .map_or(f64::from(run.generations), |g| f64::from(g.generation)),
        })
    }
}

/// One run's final values.
#[derive(Debug, Clone, Serialize)]
pub struct RunFinal {
    /// Run id.
    pub run: u64,
    /// Method.
    pub method: Method,
    /// Replicate.
    pub replicate: u32,
    /// State when the report was made.
    pub state: RunState,
    /// Generations stored.
    pub generations: u32,
    /// The measure compared.
    pub value: f64,
    /// Generation of the final champion.
    pub champion_generation: u32,
    /// Modules the final champion owns.
    pub modules: u32,
    /// Brains it used in at least one step.
    pub brains_used: usize,
    /// Brains it used in at least 5% of its robot-steps.
    pub brains_used_5pct: usize,
}

/// One method's summary in one domain.
#[derive(Debug, Clone, Serialize)]
pub struct MethodSummary {
    /// Method.
    pub method: Method,
    /// Runs with at least one generation.
    pub runs: usize,
    /// Runs finished.
    pub done: usize,
    /// Mean of the measure.
    pub mean: f64,
    /// Median of the measure.
    pub median: f64,
    /// Runs whose champion reached the goal of [`solved_goal`]; `None` where
    /// there is no goal (a patrol domain without a stop fitness).
    pub solved: Option<usize>,
    /// Mean modules of the final champions.
    pub mean_modules: f64,
    /// Mean brains used (at least one step).
    pub mean_brains_used: f64,
    /// Mean brains used (at least 5% of steps).
    pub mean_brains_used_5pct: f64,
    /// Most brains any champion used in at least 5% of steps.
    pub max_brains_used_5pct: usize,
}

/// One pairwise comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Pair {
    /// The worse method of the pair (row of the table).
    pub row: Method,
    /// The better one (column).
    pub column: Method,
    /// Mann-Whitney U of the row's sample.
    pub u: f64,
    /// Two-tailed p.
    pub p: f64,
    /// Bonferroni-corrected p, capped at 1.
    pub p_bonferroni: f64,
    /// Whether p is exact.
    pub exact: bool,
}

/// The species of one run over its generations (the species figure).
#[derive(Debug, Clone, Serialize)]
pub struct SpeciesRun {
    /// Run id.
    pub run: u64,
    /// Method.
    pub method: Method,
    /// Replicate.
    pub replicate: u32,
    /// Per stored generation that recorded them: the generation and its
    /// species' sizes in ascending id.
    pub generations: Vec<(u32, Vec<SpeciesSize>)>,
}

/// Everything shown about one domain.
#[derive(Debug, Clone, Serialize)]
pub struct DomainAnalysis {
    /// Domain.
    pub domain: Domain,
    /// What is compared.
    pub measure: Measure,
    /// Champion fitness curves, in method order.
    pub curves: Vec<Curve>,
    /// Species count curves, in method order.
    pub species: Vec<Curve>,
    /// The champion CPPN's neurons, in method order.
    pub neurons: Vec<Curve>,
    /// The champion CPPN's links, in method order.
    pub links: Vec<Curve>,
    /// The champion's modules, in method order.
    pub modules: Vec<Curve>,
    /// Per method, the species sizes of its run of the chosen replicate
    /// (the report's `--species-replicate`, 0 by default), if it has one.
    #[serde(skip)]
    pub species_runs: Vec<SpeciesRun>,
    /// Methods ordered worst to best by mean measure.
    pub order: Vec<Method>,
    /// Per method, in `order`.
    pub methods: Vec<MethodSummary>,
    /// Per run.
    pub runs: Vec<RunFinal>,
    /// Kruskal-Wallis over the methods (None with fewer than two methods).
    pub kruskal_wallis: Option<KruskalWallis>,
    /// Pairwise tests, `order` rows below the diagonal.
    pub pairs: Vec<Pair>,
    /// Number of comparisons Bonferroni corrects for.
    pub comparisons: usize,
}

/// Analyses every domain of an experiment; the species figure shows each
/// method's run of replicate `species_replicate`.
pub fn analyse(data: &ExperimentData, species_replicate: u32) -> Vec<DomainAnalysis> {
    data.domains()
        .into_iter()
        .map(|d| analyse_domain(data, d, species_replicate))
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// Mean and Student-t band of a sample at [`CONFIDENCE`].
pub fn mean_band(v: &[f64]) -> (f64, f64, f64) {
    let m = mean(v);
    if v.len() < 2 {
        return (m, m, m);
    }
    let n = v.len() as f64;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    let t = StudentsT::new(0.0, 1.0, n - 1.0)
        .expect("n - 1 > 0 degrees of freedom")
        .inverse_cdf(0.5 + CONFIDENCE / 2.0);
    let h = t * (var / n).sqrt();
    (m, m - h, m + h)
}

/// A run's value at a generation: stored, or, for a finished run (stopped
/// early by the stop fitness), its final value.
fn value_at(run: &RunData, g: u32, value: impl Fn(&GenerationStats) -> f64) -> Option<f64> {
    let i = g.checked_sub(1)? as usize;
    match run.history.get(i) {
        Some(p) => Some(value(p)),
        None if run.state == RunState::Done => run.history.last().map(value),
        None => None,
    }
}

/// The champion fitness curves of one domain's runs, in method order (the
/// live page's curves: the same as the report's).
pub fn fitness_curves(runs: &[RunData], domain: Domain) -> Vec<Curve> {
    let (runs, methods) = domain_runs(runs, domain);
    curves_of(&runs, &methods, |g| g.champion_fitness)
}

/// A domain's runs with at least one generation, and their methods in the
/// canonical order.
fn domain_runs(runs: &[RunData], domain: Domain) -> (Vec<&RunData>, Vec<Method>) {
    let runs: Vec<&RunData> = runs
        .iter()
        .filter(|r| r.domain == domain && !r.history.is_empty())
        .collect();
    let methods: Vec<Method> = Method::ALL
        .iter()
        .copied()
        .filter(|m| runs.iter().any(|r| r.method == *m))
        .collect();
    (runs, methods)
}

/// One curve per method of `value` over the generations every run of the
/// method has reached (an unfinished run dropping out would bias the mean).
fn curves_of(
    runs: &[&RunData],
    methods: &[Method],
    value: impl Fn(&GenerationStats) -> f64 + Copy,
) -> Vec<Curve> {
    let last = runs
        .iter()
        .map(|r| r.history.len() as u32)
        .max()
        .unwrap_or(0);
    methods
        .iter()
        .map(|&m| {
            let mine: Vec<&&RunData> = runs.iter().filter(|r| r.method == m).collect();
            let points = (1..=last)
                .filter_map(|g| {
                    let v: Vec<f64> = mine.iter().filter_map(|r| value_at(r, g, value)).collect();
                    (v.len() == mine.len()).then(|| {
                        let (mean, low, high) = mean_band(&v);
                        CurvePoint {
                            generation: g,
                            n: v.len(),
                            mean,
                            low,
                            high,
                        }
                    })
                })
                .collect();
            Curve { method: m, points }
        })
        .collect()
}

fn analyse_domain(data: &ExperimentData, domain: Domain, species_replicate: u32) -> DomainAnalysis {
    let measure = Measure::of(domain);
    let (runs, methods) = domain_runs(&data.runs, domain);
    let curves = curves_of(&runs, &methods, |g| g.champion_fitness);
    let species = curves_of(&runs, &methods, |g| f64::from(g.species));
    let neurons = curves_of(&runs, &methods, |g| f64::from(g.champion_neurons));
    let links = curves_of(&runs, &methods, |g| f64::from(g.champion_links));
    let modules = curves_of(&runs, &methods, |g| f64::from(g.champion_modules));
    let species_runs = methods
        .iter()
        .filter_map(|&m| {
            let r = runs
                .iter()
                .find(|r| r.method == m && r.replicate == species_replicate)?;
            Some(SpeciesRun {
                run: r.id,
                method: m,
                replicate: r.replicate,
                generations: r
                    .history
                    .iter()
                    .filter(|g| !g.species_sizes.is_empty())
                    .map(|g| (g.generation, g.species_sizes.clone()))
                    .collect(),
            })
        })
        .collect();
    let finals: Vec<RunFinal> = runs
        .iter()
        .filter_map(|r| {
            let value = measure.value(r)?;
            let last = r.history.last()?;
            let steps = r.champion.as_ref().map(|c| c.brain_steps.as_slice());
            Some(RunFinal {
                run: r.id,
                method: r.method,
                replicate: r.replicate,
                state: r.state,
                generations: last.generation,
                value,
                champion_generation: r.champion.as_ref().map_or(0, |c| c.generation),
                modules: last.champion_modules,
                brains_used: steps.map_or(0, |s| common::evaluate::brains_used(s, 0.0)),
                brains_used_5pct: steps.map_or(0, |s| common::evaluate::brains_used(s, USE_SHARE)),
            })
        })
        .collect();
    let sample = |m: Method| -> Vec<f64> {
        finals
            .iter()
            .filter(|f| f.method == m)
            .map(|f| f.value)
            .collect()
    };
    let mut order = methods.clone();
    // Worst first; equal means keep the canonical method order.
    order.sort_by(|&a, &b| {
        let (ma, mb) = (mean(&sample(a)), mean(&sample(b)));
        if measure.higher_is_better() {
            ma.total_cmp(&mb)
        } else {
            mb.total_cmp(&ma)
        }
    });
    let summaries = order
        .iter()
        .map(|&m| {
            let mine: Vec<&RunFinal> = finals.iter().filter(|f| f.method == m).collect();
            let v = sample(m);
            let n = mine.len().max(1) as f64;
            let solved = solved_goal(domain, data.stop_at_fitness).map(|goal| {
                runs.iter()
                    .filter(|r| r.method == m)
                    .filter(|r| r.history.iter().any(|g| g.champion_fitness >= goal))
                    .count()
            });
            MethodSummary {
                method: m,
                runs: mine.len(),
                done: mine.iter().filter(|f| f.state == RunState::Done).count(),
                mean: mean(&v),
                median: median(&v),
                solved,
                mean_modules: mine.iter().map(|f| f64::from(f.modules)).sum::<f64>() / n,
                mean_brains_used: mine.iter().map(|f| f.brains_used as f64).sum::<f64>() / n,
                mean_brains_used_5pct: mine.iter().map(|f| f.brains_used_5pct as f64).sum::<f64>()
                    / n,
                max_brains_used_5pct: mine.iter().map(|f| f.brains_used_5pct).max().unwrap_or(0),
            }
        })
        .collect();
    let samples: Vec<Vec<f64>> = order.iter().map(|&m| sample(m)).collect();
    let comparisons = order.len() * order.len().saturating_sub(1) / 2;
    let kruskal_wallis = (order.len() >= 2).then(|| {
        let slices: Vec<&[f64]> = samples.iter().map(Vec::as_slice).collect();
        stats::kruskal_wallis(&slices)
    });
    let mut pairs = Vec::with_capacity(comparisons);
    for i in 1..order.len() {
        for j in 0..i {
            let t = stats::mann_whitney(&samples[i], &samples[j]);
            pairs.push(Pair {
                row: order[i],
                column: order[j],
                u: t.u,
                p: t.p,
                p_bonferroni: stats::bonferroni(t.p, comparisons),
                exact: t.exact,
            });
        }
    }
    DomainAnalysis {
        domain,
        measure,
        curves,
        species,
        neurons,
        links,
        modules,
        species_runs,
        order,
        methods: summaries,
        runs: finals,
        kruskal_wallis,
        pairs,
        comparisons,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_is_the_student_t_interval() {
        // Sample 1..=5: mean 3, sd sqrt(2.5); t(0.975, 4) = 2.7764451051977987
        // (R: qt(0.975, 4)).
        let (m, lo, hi) = mean_band(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        let h = 2.7764451051977987 * (2.5f64 / 5.0).sqrt();
        assert_eq!(m, 3.0);
        assert!((lo - (3.0 - h)).abs() < 1e-9 && (hi - (3.0 + h)).abs() < 1e-9);
        assert_eq!(mean_band(&[7.0]), (7.0, 7.0, 7.0));
    }

    #[test]
    fn only_a_domain_with_a_maximum_or_a_stop_fitness_has_a_goal() {
        assert_eq!(solved_goal(Domain::DualTask, None), Some(1.0));
        assert_eq!(solved_goal(Domain::TwoRooms, None), Some(1.0));
        assert_eq!(solved_goal(Domain::TeamPatrol, None), None);
        assert_eq!(solved_goal(Domain::LonePatrol, None), None);
        assert_eq!(solved_goal(Domain::LonePatrol, Some(5500.0)), Some(5500.0));
        assert_eq!(solved_goal(Domain::DualTask, Some(0.9)), Some(0.9));
    }
}
