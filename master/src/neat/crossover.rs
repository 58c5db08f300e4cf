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
    let (first_dominant, combine) = dominance(rng, f1, f2, combine);
    if !combine {
        return uncombined_child(rng, g1, g2, first_dominant);
    }
    let child = ChildLinks::for_parents(g1.links().len(), g2.links().len());
    crossover_with(rng, g1, g2, first_dominant, combine, child)
}

/// The first two draws: whether parent 1 dominates (a draw only on a tie),
/// then whether the dominated parent's unmatched genes are combined in.
fn dominance(rng: &mut RunRng, f1: f64, f2: f64, combine: f64) -> (bool, bool) {
    let first_dominant = if f1 > f2 {
        true
    } else if f2 > f1 {
        false
    } else {
        rng.uniform() < TIE_FIRST_DOMINANT
    };
    (first_dominant, rng.uniform() < combine)
}

/// [`crossover_with`]'s child when the other parent's unmatched genes are
/// left out (nine children in ten at the spec's `combine_disjoint_excess`
/// of 0.1, `docs/spec/neat.md` 5.6): one gene for each of the dominant parent's, in its order, a
/// matched one from either parent by a draw. Those genes are gathered as a
/// plain list, the dominant parent's links with the other's matched genes
/// put in where drawn, and checked to be parent 1 reweighted
/// ([`Genome::reweighted_list`]), as most children are whichever parent
/// dominates, because the two are mostly of one structure. Only a list that
/// is not goes through a [`ChildLinks`], fed the same genes in the same
/// order, so the child is the general one in every case
/// (`tests::an_uncombined_child_is_the_general_child`). Gathering through a
/// `ChildLinks` looked up every gene's pair, about 45 instructions per gene
/// (`docs/performance.md` section 3, seventeenth round).
fn uncombined_child(
    rng: &mut RunRng,
    g1: &Genome,
    g2: &Genome,
    first_dominant: bool,
) -> Result<(Genome, bool), GenomeError> {
    let (a, b) = (g1.links(), g2.links());
    let (dominant, other) = if first_dominant { (a, b) } else { (b, a) };
    let mut links = dominant.to_vec();
    let mut rest = other;
    for gene in links.iter_mut() {
        // The other parent's genes below this one are unmatched, and left out.
        while let Some((y, after)) = rest.split_first() {
            if y.innovation >= gene.innovation {
                break;
            }
            rest = after;
        }
        if let Some((y, after)) = rest.split_first()
            && y.innovation == gene.innovation
        {
            let from_first = rng.uniform() <= MATCHED_FROM_FIRST;
            if from_first != first_dominant {
                *gene = *y;
            }
            rest = after;
        }
    }
    let limits = GenomeLimits::default();
    match Genome::reweighted_list(g1, links, &limits) {
        Ok(genome) => Ok((genome, true)),
        Err(links) => {
            let mut child = ChildLinks::for_parents(a.len(), b.len());
            for gene in &links {
                child.add(gene, true);
            }
            finish(g1, g2, child, &limits)
        }
    }
}

/// [`crossover`] after its first two draws, gathering the child's links
/// into `child` (empty), which finds them by their ends with a hash table
/// or a filter. `crossover` takes this way only for combined children; for
/// the others it is the general way that `uncombined_child` is tested
/// against.
fn crossover_with(
    rng: &mut RunRng,
    g1: &Genome,
    g2: &Genome,
    first_dominant: bool,
    combine: bool,
    mut child: ChildLinks,
) -> Result<(Genome, bool), GenomeError> {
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
    finish(g1, g2, child, &GenomeLimits::default())
}

/// The child made of the gathered links. A child with parent 1's structure
/// is parent 1's neurons with the new links; any other is made from both
/// parents' neurons. When parent 1 has a hidden neuron that is no link's
/// end, `child_of` leaves it out, so the child is not parent 1's structure
/// either way.
fn finish(
    g1: &Genome,
    g2: &Genome,
    child: ChildLinks,
    limits: &GenomeLimits,
) -> Result<(Genome, bool), GenomeError> {
    // Matched and unmatched genes were taken in ascending innovation order.
    debug_assert!(child.links().is_sorted_by_key(|l| l.innovation));
    match Genome::reweighted_child(g1, child, limits) {
        Ok(genome) => Ok((genome, true)),
        Err(child) => Genome::child_of(g1, g2, child, g1.module_width() == 3, limits)
            .map(|genome| (genome, false)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::genome::Link;
    use common::sample::sample_genome;
    use common::{Domain, Method};

    /// `g`'s neurons with `links` (valid ones: its own links reweighted,
    /// thinned, disabled or under other innovations).
    fn with_links(g: &Genome, links: Vec<Link>) -> Genome {
        Genome::new(
            g.neurons().to_vec(),
            links,
            g.module_width() == 3,
            &Default::default(),
        )
        .expect("the parent's neurons with these links are valid")
    }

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
        with_links(g, links)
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
            let (dominant, combined) = dominance(&mut r1, f1, f2, combine);
            assert_eq!(dominance(&mut r2, f1, f2, combine), (dominant, combined));
            let by_filter = crossover_with(
                &mut r1,
                &g1,
                &g2,
                dominant,
                combined,
                ChildLinks::new(room, false),
            );
            let by_table = crossover_with(
                &mut r2,
                &g1,
                &g2,
                dominant,
                combined,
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

    /// `uncombined_child` is `crossover_with`'s child without combining,
    /// with either parent dominant, and leaves the generator where it does:
    /// on parents that share genes (a reweighted copy of parent 1, thinned
    /// or whole, or another sampled genome), and on those where the plain
    /// list is not parent 1 reweighted, so that the `ChildLinks` path must
    /// answer: matched innovations on other pairs (which can repeat a pair)
    /// and on disabled links.
    #[test]
    fn an_uncombined_child_is_the_general_child() {
        let mut rng = RunRng::new(17);
        // Children that are parent 1 reweighted, by whether it dominated.
        let (mut reweighted, mut other, mut drawn) = ([0, 0], 0, 0);
        for case in 0..800u64 {
            let (d, m) = (
                Domain::ALL[case as usize % 4],
                Method::ALL[case as usize % 8],
            );
            let g1 = sample_genome(d, m, case, (case % 9) as usize);
            let a = g1.links();
            let g2 = match case % 4 {
                0 => sample_genome(d, m, case + 1000, (case % 7) as usize),
                1 => {
                    let keep = if (case / 4) % 2 == 0 { 0.8 } else { 1.0 };
                    let mut links = Vec::new();
                    for l in a {
                        if rng.uniform() < keep {
                            let weight = rng.uniform() * 3.0 - 1.5;
                            links.push(Link { weight, ..*l });
                        }
                    }
                    with_links(&g1, links)
                }
                2 => {
                    // Each link under its successor's innovation.
                    let mut links = a.to_vec();
                    for k in 0..links.len() {
                        links[k].innovation = a
                            .get(k + 1)
                            .map_or(a[k].innovation + 1000, |n| n.innovation);
                    }
                    with_links(&g1, links)
                }
                _ => {
                    let links = a
                        .iter()
                        .map(|l| Link {
                            enabled: rng.uniform() < 0.7,
                            weight: rng.uniform() * 3.0 - 1.5,
                            ..*l
                        })
                        .collect();
                    with_links(&g1, links)
                }
            };
            let (mut r1, mut r2) = (rng.clone(), rng.clone());
            let first_dominant = (case / 8) % 2 == 0;
            let fast = uncombined_child(&mut r1, &g1, &g2, first_dominant);
            let child = ChildLinks::for_parents(a.len(), g2.links().len());
            let general = crossover_with(&mut r2, &g1, &g2, first_dominant, false, child);
            assert_eq!(fast, general, "case {case}");
            let (after1, after2) = (r1.uniform(), r2.uniform());
            assert_eq!(after1.to_bits(), after2.to_bits(), "case {case}");
            drawn += usize::from(after1.to_bits() != rng.clone().uniform().to_bits());
            match fast {
                Ok((_, true)) => reweighted[usize::from(first_dominant)] += 1,
                _ => other += 1,
            }
            rng.uniform();
        }
        assert!(
            reweighted.iter().all(|&n| n > 40),
            "children that were parent 1 reweighted (parent 2, 1 dominant): {reweighted:?}"
        );
        assert!(other > 200, "only {other} children took the general path");
        assert!(drawn > 500, "only {drawn} children drew for a matched gene");
    }
}
