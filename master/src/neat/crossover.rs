//! Crossover of two parents (`docs/spec/neat.md` 5.6), copying genes so parents never change.

use common::genome::{ChildLinks, Genome, GenomeError, GenomeLimits};
use common::rng::RunRng;

/// Probability that a matched gene comes from parent 1 (`u <= 0.5`, `docs/spec/neat.md` 5.6).
pub const MATCHED_FROM_FIRST: f64 = 0.5;
/// Probability that parent 1 dominates when the fitnesses are equal.
pub const TIE_FIRST_DOMINANT: f64 = 0.5;

/// The child of parent 1 (`g1`, fitness `f1`) and parent 2, and whether it
/// is parent 1 with other weights ([`Genome::same_structure`]), as most
/// children are: each gene came from parent 1, or matched one of its genes.
///
/// Draws: the tie test (only when f1 == f2), the combine flag (`u <
/// combine`), then one draw per matched gene in innovation order.
pub fn crossover(
    rng: &mut RunRng,
    g1: &Genome,
    f1: f64,
    g2: &Genome,
    f2: f64,
    combine: f64,
) -> Result<(Genome, bool), GenomeError> {
    let child = ChildLinks::for_parents(g1.links().len(), g2.links().len());
    crossover_with(rng, g1, f1, g2, f2, combine, child)
}

/// [`crossover`], gathering the child's links into `child` (empty), which
/// finds them by their ends with a hash table or a filter.
fn crossover_with(
    rng: &mut RunRng,
    g1: &Genome,
    f1: f64,
    g2: &Genome,
    f2: f64,
    combine: f64,
    mut child: ChildLinks,
) -> Result<(Genome, bool), GenomeError> {
    let first_dominant = if f1 > f2 {
        true
    } else if f2 > f1 {
        false
    } else {
        rng.uniform() < TIE_FIRST_DOMINANT
    };
    let combine = rng.uniform() < combine;
    let (a, b) = (g1.links(), g2.links());
    // A gene whose pair the child already has only sets that link's weight
    // (when `overwrite`): `ChildLinks::add`.
    let mut add = |gene, overwrite| child.add(gene, overwrite);
    let (mut i, mut j) = (0, 0);
    while i < a.len() || j < b.len() {
        if i < a.len() && j < b.len() && a[i].innovation == b[j].innovation {
            let gene = if rng.uniform() <= MATCHED_FROM_FIRST {
                &a[i]
            } else {
                &b[j]
            };
            add(gene, true);
            i += 1;
            j += 1;
        } else if j >= b.len() || (i < a.len() && a[i].innovation < b[j].innovation) {
            if first_dominant {
                add(&a[i], true);
            } else if combine {
                add(&a[i], false);
            }
            i += 1;
        } else {
            if !first_dominant {
                add(&b[j], true);
            } else if combine {
                add(&b[j], false);
            }
            j += 1;
        }
    }
    // Matched and unmatched genes were taken in ascending innovation order.
    debug_assert!(child.links().is_sorted_by_key(|l| l.innovation));
    // A child with parent 1's structure is parent 1's neurons with the new
    // links; any other is made from both parents' neurons. When parent 1
    // has a hidden neuron that is no link's end, `child_of` leaves it out,
    // so the child is not parent 1's structure either way.
    let limits = GenomeLimits::default();
    match Genome::reweighted_child(g1, child, &limits) {
        Ok(genome) => Ok((genome, true)),
        Err(child) => Genome::child_of(g1, g2, child, g1.module_width() == 3, &limits)
            .map(|genome| (genome, false)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::genome::Link;
    use common::sample::sample_genome;
    use common::{Domain, Method};

    /// `g` with its links given new innovation ids from `base` on and new
    /// weights: the same (source, target) pairs under other genes, as two
    /// generations' separate innovation tables can make them.
    fn reinnovated(g: &Genome, base: u64, rng: &mut RunRng) -> Genome {
        let links = g
            .links()
            .iter()
            .enumerate()
            .map(|(k, l)| Link {
                innovation: base + 2 * k as u64,
                weight: rng.uniform() * 3.0 - 1.5,
                ..*l
            })
            .collect();
        Genome::new(
            g.neurons().to_vec(),
            links,
            g.module_width() == 3,
            &Default::default(),
        )
        .expect("same structure")
    }

    #[test]
    fn the_pair_filter_child_is_the_hash_table_child() {
        // Parents that share (source, target) pairs under different
        // innovations, with equal and unequal fitness and both combine
        // settings: the filter and the table must give the same child and
        // leave the generator in the same state. The flag must say whether
        // the child is parent 1 with other weights.
        let mut rng = RunRng::new(11);
        let (mut repeats, mut reweighted) = (0, 0);
        for case in 0..600u64 {
            let (d, m) = (
                Domain::ALL[case as usize % 4],
                Method::ALL[case as usize % 8],
            );
            let g1 = sample_genome(d, m, case, (case % 9) as usize);
            let other = sample_genome(d, m, case + 1000, (case % 7) as usize);
            let g2 = if case % 3 == 0 {
                other
            } else {
                reinnovated(&g1, 5000 + case, &mut rng)
            };
            let (f1, f2) = if case % 5 == 0 {
                (1.0, 1.0)
            } else {
                (1.0 + (case % 2) as f64, 1.5)
            };
            let combine = if case % 4 < 2 { 1.0 } else { 0.0 };
            let (mut r1, mut r2) = (rng.clone(), rng.clone());
            let room = g1.links().len().max(g2.links().len());
            let by_filter = crossover_with(
                &mut r1,
                &g1,
                f1,
                &g2,
                f2,
                combine,
                ChildLinks::new(room, false),
            );
            let by_table = crossover_with(
                &mut r2,
                &g1,
                f1,
                &g2,
                f2,
                combine,
                ChildLinks::new(room, true),
            );
            assert_eq!(by_filter, by_table, "case {case}");
            assert_eq!(
                r1.uniform().to_bits(),
                r2.uniform().to_bits(),
                "case {case}"
            );
            let (child, like_first) = by_table.expect("valid parents make a valid child");
            assert_eq!(like_first, g1.same_structure(&child), "case {case}");
            reweighted += usize::from(like_first);
            repeats += usize::from(child.links().len() < g1.links().len() + g2.links().len());
            rng.uniform();
        }
        assert!(repeats > 300, "only {repeats} cases merged a repeated pair");
        assert!(
            reweighted > 60,
            "only {reweighted} children were parent 1's structure"
        );
    }
}
