//! Compatibility distance and species (`docs/spec/neat.md` 5.7).

use common::genome::Genome;
use serde::{Deserialize, Serialize};

use super::config::NeatConfig;

/// The compatibility distance: link lists compared by innovation id from the
/// highest down; each unmatched gene adds its coefficient (excess above the
/// other genome's highest id, disjoint otherwise; both 1.0 in the paper) and
/// each matched pair `weight_coefficient * |dw|`, in that order; when one
/// list runs out, the rest of the other (below the first's lowest id, so
/// disjoint) is added in a single addition. Nothing is normalised.
pub fn distance(a: &Genome, b: &Genome, cfg: &NeatConfig) -> f64 {
    walk(a, b, cfg, f64::NAN)
}

/// `distance(a, b, cfg) < threshold`, stopping once the partial sum has
/// reached the threshold, as the original does (`docs/spec/neat.md` 5.7;
/// here checked after each unmatched gene, see `walk`).
/// Exact: every term is at least 0 (the coefficients are checked to be,
/// here as well as in the config), and adding a non-negative number never
/// lowers a sum under round-to-nearest, so once the sum is at or above the
/// threshold the whole distance is too (or NaN, which is not below it
/// either). It saved about 30% of the walk's instructions on the dual task
/// (`docs/performance.md` section 3, fourth round).
pub fn closer_than(a: &Genome, b: &Genome, cfg: &NeatConfig, threshold: f64) -> bool {
    let monotone = cfg.excess_coefficient >= 0.0
        && cfg.disjoint_coefficient >= 0.0
        && cfg.weight_coefficient >= 0.0;
    let stop = if monotone { threshold } else { f64::NAN };
    walk(a, b, cfg, stop) < threshold
}

/// The distance's sum in its fixed order, returned early (the partial sum)
/// once it is at or above `stop` (never, for NaN).
///
/// The lists are walked from their ends as runs of matched genes, each run
/// down the two lists' tails of equal length with one counter (no index to
/// check against either length), with one unmatched gene between two runs. The partial
/// sum is compared with `stop` only after an unmatched gene, not at every
/// matched one: the sum never falls, so when it is checked changes when the
/// walk stops but not whether [`closer_than`] answers yes. The additions
/// are the same ones in the same order (`tests::the_walk_sums_as_the_spec_reads`).
/// The loop before this one checked both lengths and the stop at every
/// gene: 25 instructions per matched gene against 12 (`docs/performance.md`
/// section 3, seventeenth round).
#[inline(always)]
fn walk(a: &Genome, b: &Genome, cfg: &NeatConfig, stop: f64) -> f64 {
    let (mut a, mut b) = (a.links(), b.links());
    let top = |l: &[common::genome::Link]| l.last().map_or(0, |x| x.innovation);
    let (top_a, top_b) = (top(a), top(b));
    let unmatched = |id: u64, other_top: u64| {
        if id > other_top {
            cfg.excess_coefficient
        } else {
            cfg.disjoint_coefficient
        }
    };
    let mut d = 0.0;
    loop {
        // The two tails of equal length, walked down with one counter.
        let n = a.len().min(b.len());
        let (tail_a, tail_b) = (&a[a.len() - n..], &b[b.len() - n..]);
        let mut k = n;
        while k > 0 {
            let (x, y) = (&tail_a[k - 1], &tail_b[k - 1]);
            if x.innovation != y.innovation {
                break;
            }
            d += cfg.weight_coefficient * (x.weight - y.weight).abs();
            k -= 1;
        }
        a = &a[..a.len() - n + k];
        b = &b[..b.len() - n + k];
        let (Some((x, rest_a)), Some((y, rest_b))) = (a.split_last(), b.split_last()) else {
            break;
        };
        if x.innovation > y.innovation {
            d += unmatched(x.innovation, top_b);
            a = rest_a;
        } else {
            d += unmatched(y.innovation, top_a);
            b = rest_b;
        }
        if d >= stop {
            return d;
        }
    }
    // One list is empty: the other's rest in one addition (none when both are).
    match a.len() + b.len() {
        0 => d,
        rest => d + rest as f64 * cfg.disjoint_coefficient,
    }
}

/// One species of the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Species {
    /// Unique id; the table is walked in ascending id.
    pub id: u64,
    /// Generations since the species was created.
    pub age: u32,
    /// The age at which its best member last improved on `best_fitness`.
    pub last_improvement: u32,
    /// The best Members[0] fitness it ever had.
    pub best_fitness: f64,
    /// Flagged for stagnation (its mean fitness is penalised).
    pub stagnant: bool,
    /// Member genome ids in member order; Members[0] is the representative.
    pub members: Vec<u64>,
    /// Target size T of the last statistics pass.
    pub target: usize,
    /// Elites E of the last statistics pass.
    pub elites: usize,
}

impl Species {
    /// A new species founded by genome `first` (age 0, best 0, not flagged).
    pub fn founded(id: u64, first: u64) -> Species {
        Species {
            id,
            age: 0,
            last_improvement: 0,
            best_fitness: 0.0,
            stagnant: false,
            members: vec![first],
            target: 0,
            elites: 0,
        }
    }
}

/// `.NET Math.Round`: half to even (`docs/spec/neat.md` 5.1).
pub fn round_half_even(x: f64) -> usize {
    x.round_ties_even().max(0.0) as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::genome::{GenomeLimits, Link};
    use common::sample::initial_genome;
    use common::{Domain, Method};

    fn with(g: &Genome, links: Vec<Link>) -> Genome {
        Genome::new(g.neurons().to_vec(), links, false, &GenomeLimits::default()).unwrap()
    }

    #[test]
    fn distance_counts_unmatched_genes_and_weight_differences() {
        let cfg = NeatConfig::default();
        let g = initial_genome(Domain::DualTask, Method::OneModule, 1);
        assert_eq!(distance(&g, &g, &cfg), 0.0);
        let mut l = g.links().to_vec();
        l[0].weight += 1.0;
        let h = with(&g, l.clone());
        assert_eq!(
            distance(&g, &h, &cfg),
            0.1 * (g.links()[0].weight - l[0].weight).abs()
        );
        // Drop three links from one: three unmatched genes.
        let k = with(&g, g.links()[3..].to_vec());
        assert_eq!(distance(&g, &k, &cfg), 3.0);
        assert_eq!(distance(&k, &g, &cfg), 3.0);
        // An excess gene beyond the other's highest id.
        let mut m = g.links().to_vec();
        m.push(Link {
            innovation: 500,
            source: 1,
            target: 6,
            weight: 0.1,
            enabled: true,
        });
        let m = with(
            &g,
            m.into_iter()
                .filter(|x| !(x.source == 1 && x.target == 6 && x.innovation != 500))
                .collect(),
        );
        assert_eq!(distance(&g, &m, &cfg), 2.0);
    }

    /// The early stop never changes an answer: `closer_than` is `distance <
    /// threshold` on random pairs (shared, dropped and re-weighted genes,
    /// excess on either side), at thresholds around the exact distance, at
    /// infinite, NaN and negative thresholds, and with a negative
    /// coefficient (where it must not stop early).
    #[test]
    fn closer_than_is_the_distance_below_the_threshold() {
        let mut rng = common::rng::RunRng::new(21);
        let base = common::sample::sample_genome(Domain::DualTask, Method::OneModule, 4, 12);
        let variant = |rng: &mut common::rng::RunRng| {
            let keep = rng.uniform().max(0.2);
            let mut links = Vec::new();
            for l in base.links() {
                if rng.uniform() < keep {
                    let weight = if rng.uniform() < 0.5 {
                        l.weight
                    } else {
                        rng.uniform() * 6.0 - 3.0
                    };
                    links.push(Link { weight, ..*l });
                }
            }
            with(&base, links)
        };
        let negative = NeatConfig {
            weight_coefficient: -0.1,
            ..Default::default()
        };
        let (mut below, mut not_below) = (0, 0);
        for _ in 0..2_000 {
            let (a, b) = (variant(&mut rng), variant(&mut rng));
            for cfg in [NeatConfig::default(), negative.clone()] {
                let d = distance(&a, &b, &cfg);
                for t in [
                    d,
                    d.next_up(),
                    d.next_down(),
                    d * rng.uniform(),
                    d * (1.0 + rng.uniform()),
                    rng.uniform() * 20.0,
                    0.0,
                    -0.0,
                    -1.0,
                    f64::INFINITY,
                    f64::NAN,
                ] {
                    let want = d < t;
                    assert_eq!(closer_than(&a, &b, &cfg, t), want, "d {d}, threshold {t}");
                    if want { below += 1 } else { not_below += 1 }
                }
            }
        }
        assert!(
            below > 5_000 && not_below > 5_000,
            "{below} below, {not_below} not"
        );
    }

    /// The distance as `docs/spec/neat.md` 5.7 reads, written plainly (the
    /// walk before it took genes off the slices): indices from the ends,
    /// every term added in order, the rest of one list in one addition.
    fn spec_distance(a: &Genome, b: &Genome, cfg: &NeatConfig) -> f64 {
        let (a, b) = (a.links(), b.links());
        let top_a = a.last().map_or(0, |x| x.innovation);
        let top_b = b.last().map_or(0, |x| x.innovation);
        let (mut i, mut j) = (a.len(), b.len());
        let mut d = 0.0;
        loop {
            match (i, j) {
                (0, 0) => return d,
                (0, rest) | (rest, 0) => return d + rest as f64 * cfg.disjoint_coefficient,
                _ => {}
            }
            let (x, y) = (&a[i - 1], &b[j - 1]);
            if x.innovation == y.innovation {
                d += cfg.weight_coefficient * (x.weight - y.weight).abs();
                i -= 1;
                j -= 1;
            } else if x.innovation > y.innovation {
                d += if x.innovation > top_b {
                    cfg.excess_coefficient
                } else {
                    cfg.disjoint_coefficient
                };
                i -= 1;
            } else {
                d += if y.innovation > top_a {
                    cfg.excess_coefficient
                } else {
                    cfg.disjoint_coefficient
                };
                j -= 1;
            }
        }
    }

    /// `distance` is the spec's sum bit for bit on random pairs: shared,
    /// dropped and re-weighted genes, excess on either side, an empty list,
    /// and coefficients that make an empty rest's product matter (an
    /// infinite disjoint coefficient times 0 would be NaN).
    #[test]
    fn the_walk_sums_as_the_spec_reads() {
        let mut rng = common::rng::RunRng::new(33);
        let base = common::sample::sample_genome(Domain::DualTask, Method::OneModule, 9, 12);
        let variant = |rng: &mut common::rng::RunRng| {
            let keep = rng.uniform();
            let mut links = Vec::new();
            for l in base.links() {
                if rng.uniform() < keep {
                    let weight = rng.uniform() * 6.0 - 3.0;
                    links.push(Link { weight, ..*l });
                }
            }
            with(&base, links)
        };
        let configs = [
            NeatConfig::default(),
            NeatConfig {
                excess_coefficient: 0.7,
                disjoint_coefficient: 1.3,
                weight_coefficient: 0.37,
                ..Default::default()
            },
            NeatConfig {
                disjoint_coefficient: f64::INFINITY,
                ..Default::default()
            },
        ];
        let mut nonzero = 0;
        for _ in 0..3_000 {
            let (a, b) = (variant(&mut rng), variant(&mut rng));
            for cfg in &configs {
                let (got, want) = (distance(&a, &b, cfg), spec_distance(&a, &b, cfg));
                assert_eq!(got.to_bits(), want.to_bits(), "{got} against {want}");
                nonzero += usize::from(want != 0.0);
            }
        }
        assert!(nonzero > 5_000, "{nonzero} non-zero distances");
    }

    #[test]
    fn round_is_half_to_even() {
        assert_eq!(
            [0.5, 1.5, 2.5, 3.5, 2.4, 2.6].map(round_half_even),
            [0, 2, 2, 4, 2, 3]
        );
    }
}
