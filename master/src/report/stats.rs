//! The paper's statistics (`docs/spec/evolution.md` section 6): Kruskal-Wallis
//! over the methods, then pairwise two-tailed Mann-Whitney U tests,
//! Bonferroni-corrected.
//!
//! Mann-Whitney is exact (the full null distribution of U) when there are
//! no ties, and otherwise the normal approximation with tie and continuity
//! correction. Kruskal-Wallis uses the chi-square tail with tie correction.
//! Distributions come from statrs; the exact U distribution is a small
//! dynamic program, because statrs has none.

use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};

/// Largest n1 * n2 for the exact U distribution (a table of that many
/// entries per sample-size pair); beyond it the normal approximation is used.
pub const EXACT_LIMIT: usize = 250_000;

/// A Mann-Whitney U test of sample a against sample b.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MannWhitney {
    /// U of sample a: the number of pairs (x in a, y in b) with x > y, ties counting 1/2.
    pub u: f64,
    /// Two-tailed p-value.
    pub p: f64,
    /// Whether p is exact (no ties) or the normal approximation.
    pub exact: bool,
}

/// A Kruskal-Wallis test over k groups.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct KruskalWallis {
    /// The tie-corrected H statistic.
    pub h: f64,
    /// Degrees of freedom, k - 1.
    pub df: usize,
    /// Upper tail of chi-square(df) at H.
    pub p: f64,
}

/// Average ranks (1-based) of the values, and the sizes of the tie groups.
pub fn ranks(values: &[f64]) -> (Vec<f64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut r = vec![0.0; values.len()];
    let mut ties = Vec::new();
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            r[k] = avg;
        }
        if j > i {
            ties.push(j - i + 1);
        }
        i = j + 1;
    }
    (r, ties)
}

fn tie_sum(ties: &[usize]) -> f64 {
    ties.iter().map(|&t| (t * t * t - t) as f64).sum()
}

/// The number of arrangements of n1 and n2 items with each U = 0..=n1*n2
/// (`f64` counts: C(60, 30) = 1.2e17 is exact in f64 only to ~2 digits past
/// 2^53, well below what a p-value needs).
fn u_counts(n1: usize, n2: usize) -> Vec<f64> {
    // c[j][u] for the current i, built up over i.
    let max = n1 * n2;
    let mut prev: Vec<Vec<f64>> = (0..=n2)
        .map(|_| {
            let mut v = vec![0.0; max + 1];
            v[0] = 1.0;
            v
        })
        .collect();
    for i in 1..=n1 {
        let mut cur: Vec<Vec<f64>> = vec![vec![0.0; max + 1]; n2 + 1];
        cur[0][0] = 1.0;
        for j in 1..=n2 {
            for u in 0..=i * j {
                // The largest item is from the first sample (it beats all j) or the second.
                let a = if u >= j { prev[j][u - j] } else { 0.0 };
                let b = cur[j - 1][u];
                cur[j][u] = a + b;
            }
        }
        prev = cur;
    }
    prev.swap_remove(n2)
}

/// Two-tailed Mann-Whitney U test of a against b.
pub fn mann_whitney(a: &[f64], b: &[f64]) -> MannWhitney {
    let (n1, n2) = (a.len(), b.len());
    let all: Vec<f64> = a.iter().chain(b).copied().collect();
    let (r, ties) = ranks(&all);
    let r1: f64 = r[..n1].iter().sum();
    let u1 = r1 - (n1 * (n1 + 1)) as f64 / 2.0;
    let u2 = (n1 * n2) as f64 - u1;
    if n1 == 0 || n2 == 0 {
        return MannWhitney {
            u: u1,
            p: 1.0,
            exact: true,
        };
    }
    if ties.is_empty() && n1 * n2 <= EXACT_LIMIT {
        let counts = u_counts(n1, n2);
        let total: f64 = counts.iter().sum();
        let k = u1.min(u2) as usize;
        let tail: f64 = counts[..=k].iter().sum::<f64>() / total;
        return MannWhitney {
            u: u1,
            p: (2.0 * tail).min(1.0),
            exact: true,
        };
    }
    let n = (n1 + n2) as f64;
    let mu = (n1 * n2) as f64 / 2.0;
    let var = (n1 * n2) as f64 / 12.0 * ((n + 1.0) - tie_sum(&ties) / (n * (n - 1.0)));
    if var <= 0.0 {
        return MannWhitney {
            u: u1,
            p: 1.0,
            exact: false,
        };
    }
    let z = (u1.max(u2) - mu - 0.5) / var.sqrt();
    let normal = Normal::new(0.0, 1.0).expect("standard normal");
    MannWhitney {
        u: u1,
        p: (2.0 * normal.sf(z)).min(1.0),
        exact: false,
    }
}

/// Kruskal-Wallis H test over groups (each with at least one value).
pub fn kruskal_wallis(groups: &[&[f64]]) -> KruskalWallis {
    let all: Vec<f64> = groups.iter().flat_map(|g| g.iter().copied()).collect();
    let n = all.len() as f64;
    let (r, ties) = ranks(&all);
    let mut at = 0;
    let mut sum = 0.0;
    for g in groups {
        let rs: f64 = r[at..at + g.len()].iter().sum();
        sum += rs * rs / g.len() as f64;
        at += g.len();
    }
    let h = 12.0 / (n * (n + 1.0)) * sum - 3.0 * (n + 1.0);
    let correction = 1.0 - tie_sum(&ties) / (n * n * n - n);
    let h = if correction > 0.0 {
        h / correction
    } else {
        0.0
    };
    let df = groups.len().saturating_sub(1);
    let p = if df == 0 {
        1.0
    } else {
        ChiSquared::new(df as f64).expect("df >= 1").sf(h)
    };
    KruskalWallis { h, df, p }
}

/// Bonferroni correction over m comparisons, capped at 1.
pub fn bonferroni(p: f64, m: usize) -> f64 {
    (p * m as f64).min(1.0)
}

/// Groups read from `group,value` CSV text, in order of first appearance.
pub fn parse_groups(text: &str) -> Result<Vec<(String, Vec<f64>)>, String> {
    let mut groups: Vec<(String, Vec<f64>)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut cols = line.split(',').map(str::trim);
        let (Some(group), Some(value), None) = (cols.next(), cols.next(), cols.next()) else {
            return Err(format!(
                "line {}: expected two columns group,value: {line:?}",
                i + 1
            ));
        };
        let value: f64 = match value.parse() {
            Ok(v) => v,
            Err(_) if i == 0 => continue, // a header
            Err(_) => return Err(format!("line {}: {value:?} is not a number", i + 1)),
        };
        if !value.is_finite() {
            return Err(format!("line {}: {value} is not a finite number", i + 1));
        }
        match groups.iter_mut().find(|(g, _)| g == group) {
            Some((_, v)) => v.push(value),
            None => groups.push((group.to_string(), vec![value])),
        }
    }
    if groups.len() < 2 {
        return Err(format!("need at least two groups, found {}", groups.len()));
    }
    Ok(groups)
}

/// Kruskal-Wallis over every group and the pairwise Mann-Whitney tests,
/// Bonferroni-corrected over the number of pairs, as JSON.
pub fn analyse(groups: &[(String, Vec<f64>)]) -> serde_json::Value {
    let slices: Vec<&[f64]> = groups.iter().map(|(_, v)| v.as_slice()).collect();
    let kw = kruskal_wallis(&slices);
    let pairs = groups.len() * (groups.len() - 1) / 2;
    let mut pairwise = Vec::with_capacity(pairs);
    for i in 0..groups.len() {
        for j in i + 1..groups.len() {
            let m = mann_whitney(&groups[i].1, &groups[j].1);
            pairwise.push(serde_json::json!({
                "a": groups[i].0, "b": groups[j].0, "u": m.u, "p": m.p,
                "p_bonferroni": bonferroni(m.p, pairs), "exact": m.exact,
            }));
        }
    }
    serde_json::json!({
        "groups": groups.iter().map(|(g, v)| serde_json::json!({"group": g, "n": v.len()})).collect::<Vec<_>>(),
        "kruskal_wallis": kw,
        "comparisons": pairs,
        "pairwise": pairwise,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values from scipy 1.x (scipy.stats.mannwhitneyu / kruskal),
    // an independent implementation.
    const MALES: [f64; 5] = [19.0, 22.0, 16.0, 29.0, 24.0];
    const FEMALES: [f64; 4] = [20.0, 11.0, 17.0, 12.0];

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
    }

    #[test]
    fn exact_mann_whitney_matches_scipy() {
        let m = mann_whitney(&MALES, &FEMALES);
        assert_eq!(m.u, 17.0);
        assert!(m.exact);
        assert!(close(m.p, 0.1111111111111111), "{}", m.p);
    }

    #[test]
    fn two_separated_samples_of_30_give_the_papers_smallest_p() {
        // docs/spec/evolution.md section 6: 28 * 2 / C(60, 30) = 4.7e-16.
        let a: Vec<f64> = (0..30).map(f64::from).collect();
        let b: Vec<f64> = (30..60).map(f64::from).collect();
        let m = mann_whitney(&a, &b);
        assert!(m.exact);
        assert_eq!(m.u, 0.0);
        assert!((m.p - 1.691123389214474e-17).abs() < 1e-28, "{}", m.p);
        let corrected = bonferroni(m.p, 28);
        assert!(
            (corrected - 4.735145489800526e-16).abs() < 1e-27,
            "{corrected}"
        );
        assert_eq!(bonferroni(0.2, 28), 1.0);
    }

    #[test]
    fn tied_samples_use_the_normal_approximation_like_scipy() {
        let a = [1.0, 2.0, 2.0, 3.0, 4.0, 5.0];
        let b = [3.0, 4.0, 4.0, 6.0, 7.0, 8.0, 8.0];
        let m = mann_whitney(&a, &b);
        assert!(!m.exact);
        assert_eq!(m.u, 5.5);
        // statrs' and scipy's normal tails agree to ~4e-11 relative here.
        assert!(
            (m.p - 0.030482500039001426).abs() < 1e-9 * 0.0305,
            "{}",
            m.p
        );
    }

    #[test]
    fn kruskal_wallis_matches_scipy() {
        let x = [1.0, 3.0, 5.0, 7.0, 9.0];
        let y = [2.0, 4.0, 6.0, 8.0, 10.0];
        let z = [3.0, 3.0, 7.0, 11.0, 12.0];
        let k = kruskal_wallis(&[&x, &y]);
        assert!(
            (k.h - 0.2727272727272734).abs() < 1e-12 && (k.p - 0.6015081344405895).abs() < 1e-12,
            "{k:?}"
        );
        let k = kruskal_wallis(&[&x, &y, &z]);
        assert_eq!(k.df, 2);
        assert!(
            (k.h - 0.8526126126126186).abs() < 1e-12 && (k.p - 0.6529163191020502).abs() < 1e-12,
            "{k:?}"
        );
    }

    #[test]
    fn average_ranks_and_tie_groups() {
        let (r, t) = ranks(&[10.0, 20.0, 10.0, 30.0, 20.0, 20.0]);
        assert_eq!(r, vec![1.5, 4.0, 1.5, 6.0, 4.0, 4.0]);
        assert_eq!(t, vec![2, 3]);
    }
}
