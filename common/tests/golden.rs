//! Golden tests against the original experiment code: every genome in
//! `tests/golden/` (a copy of `shared/golden/`) evaluated with profile
//! `original` gives exactly the fitness (to the bit), steps per environment,
//! robot 0's brain use and the end states to the printed digits of `golden.tsv`.

use std::path::{Path, PathBuf};

mod support;

use common::evaluate::{Evaluation, evaluate};
use common::genome::{Genome, GenomeLimits};
use common::{Domain, Method, ProfileKind};
use support::brains_of;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

struct Row {
    file: String,
    domain: Domain,
    method: Method,
    fitness: String,
    steps: String,
    brains: String,
    end: String,
}

fn rows() -> Vec<Row> {
    let text = std::fs::read_to_string(golden_dir().join("golden.tsv")).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let c: Vec<&str> = l.split('\t').collect();
            assert_eq!(c.len(), 8, "golden.tsv row: {l}");
            assert_eq!(c[3], "original");
            Row {
                file: c[0].into(),
                domain: c[1].parse().unwrap(),
                method: c[2].parse().unwrap(),
                fitness: c[4].into(),
                steps: c[5].into(),
                brains: c[6].into(),
                end: c[7].into(),
            }
        })
        .collect()
}

fn eval(row: &Row) -> Evaluation {
    let text = std::fs::read_to_string(golden_dir().join(&row.file)).unwrap();
    let g = Genome::from_json(&text, &GenomeLimits::default()).unwrap();
    evaluate(&g, row.domain, row.method, ProfileKind::Original, false).unwrap()
}

/// The printed end states: per environment `(x,y,h=..,coll=n)` per robot.
fn parse_end(s: &str) -> Vec<Vec<(f64, f64, f64, u64)>> {
    s.split(';')
        .map(|env| {
            env.trim_start_matches('(')
                .trim_end_matches(')')
                .split(")(")
                .map(|r| {
                    let f: Vec<&str> = r.split(',').collect();
                    let num = |x: &str| x.split('=').next_back().unwrap().parse::<f64>().unwrap();
                    (
                        num(f[0]),
                        num(f[1]),
                        num(f[2]),
                        f[3].trim_start_matches("coll=").parse().unwrap(),
                    )
                })
                .collect()
        })
        .collect()
}

/// `printed` (as text) agrees with `value` to the printed significant digits.
fn agrees(printed: &str, value: f64) -> bool {
    let p: f64 = printed.parse().unwrap();
    if p == value {
        return true;
    }
    let mantissa = printed.split(['E', 'e']).next().unwrap();
    let digits = mantissa
        .chars()
        .filter(|c| c.is_ascii_digit())
        .collect::<String>();
    let sig = digits.trim_start_matches('0').len().max(1);
    format!("{:.*e}", sig - 1, value) == format!("{:.*e}", sig - 1, p)
}

fn printed_fields(s: &str) -> Vec<Vec<[String; 3]>> {
    s.split(';')
        .map(|env| {
            env.trim_start_matches('(')
                .trim_end_matches(')')
                .split(")(")
                .map(|r| {
                    let f: Vec<String> = r
                        .split(',')
                        .map(|x| x.split('=').next_back().unwrap().to_string())
                        .collect();
                    [f[0].clone(), f[1].clone(), f[2].clone()]
                })
                .collect()
        })
        .collect()
}

#[test]
fn original_profile_reproduces_every_golden() {
    let mut failures = Vec::new();
    let rows = rows();
    assert_eq!(rows.len(), 39);
    for row in &rows {
        let e = eval(row);
        let want: f64 = row.fitness.parse().unwrap();
        if e.fitness.to_bits() != want.to_bits() {
            failures.push(format!(
                "{}: fitness {:?}, golden {}",
                row.file, e.fitness, row.fitness
            ));
        }
        let steps = e
            .envs
            .iter()
            .map(|x| x.steps.to_string())
            .collect::<Vec<_>>()
            .join("+");
        if steps != row.steps {
            failures.push(format!("{}: steps {steps}, golden {}", row.file, row.steps));
        }
        let brains = brains_of(&e);
        if brains != row.brains {
            failures.push(format!(
                "{}: brain use {brains}, golden {}",
                row.file, row.brains
            ));
        }
        let end = parse_end(&row.end);
        let printed = printed_fields(&row.end);
        for (i, env) in e.envs.iter().enumerate() {
            for (r, robot) in env.robots.iter().enumerate() {
                let (_, _, _, coll) = end[i][r];
                let [px, py, ph] = &printed[i][r];
                let [x, y, h] = robot.final_pose;
                if !(agrees(px, x) && agrees(py, y) && agrees(ph, h)) || robot.collisions != coll {
                    failures.push(format!(
                        "{}: env {i} robot {r} end ({x:?},{y:?},h={h:?},coll={}), golden ({px},{py},h={ph},coll={coll})",
                        row.file, robot.collisions
                    ));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} golden mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn golden_copy_matches_shared() {
    // The repository carries a copy so a checkout is self-contained; where
    // shared/ sits beside the checkout (as in CI), the copy must not drift.
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/golden");
    let Ok(entries) = std::fs::read_dir(&shared) else {
        eprintln!("shared/golden not beside the checkout; nothing to compare");
        return;
    };
    for entry in entries {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap();
        // The data must not drift; the README is this project's own prose
        // (it cites the repository's docs, not shared/), so it is not compared.
        if !matches!(p.extension().and_then(|e| e.to_str()), Some("json" | "tsv")) {
            continue;
        }
        let ours = std::fs::read(golden_dir().join(name)).unwrap_or_default();
        assert_eq!(
            ours,
            std::fs::read(&p).unwrap(),
            "tests/golden/{} differs from shared/golden",
            name.to_string_lossy()
        );
    }
}
