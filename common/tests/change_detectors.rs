//! Change detectors for the `corrected` profile: the golden genomes'
//! corrected evaluations as stored in `tests/change_detectors/corrected.tsv`.
//!
//! These values were produced by this code (`worker eval --profile
//! corrected`), not by an independent reference, so they prove nothing
//! about correctness by themselves: they pin the bits so that an
//! optimisation or refactor that changes any corrected result fails here.
//! Each row was reviewed by hand against the original's golden (see the
//! file's notes in README "Exactness"). Regenerate only on purpose.

mod support;

use common::evaluate::evaluate;
use common::genome::{Genome, GenomeLimits};
use common::{Domain, Method, ProfileKind};

#[test]
fn corrected_profile_change_detectors() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests");
    let text = std::fs::read_to_string(format!("{dir}/change_detectors/corrected.tsv")).unwrap();
    let mut checked = 0;
    let mut failures = Vec::new();
    for line in text
        .lines()
        .skip(1)
        .filter(|l| !l.starts_with('#') && !l.is_empty())
    {
        let c: Vec<&str> = line.split('\t').collect();
        let (domain, method): (Domain, Method) = (c[1].parse().unwrap(), c[2].parse().unwrap());
        let g = Genome::from_json(
            &std::fs::read_to_string(format!("{dir}/golden/{}", c[0])).unwrap(),
            &GenomeLimits::default(),
        )
        .unwrap();
        let e = evaluate(&g, domain, method, ProfileKind::Corrected, false).unwrap();
        let steps = e
            .envs
            .iter()
            .map(|x| x.steps.to_string())
            .collect::<Vec<_>>()
            .join("+");
        let brains = support::brains_of(&e);
        // Poses as bit patterns, per environment and robot.
        let poses: Vec<u64> = e
            .envs
            .iter()
            .flat_map(|x| &x.robots)
            .flat_map(|r| r.final_pose)
            .map(f64::to_bits)
            .collect();
        let stored: Vec<u64> = c[7]
            .split([';', '(', ')', ','])
            .filter(|v| !v.is_empty())
            .map(|v| v.parse::<f64>().unwrap().to_bits())
            .collect();
        let want_fitness: f64 = c[4].parse().unwrap();
        let got = [
            format!("{:?}", e.fitness.to_bits()),
            steps,
            brains,
            format!("{poses:?}"),
            e.collisions.to_string(),
        ];
        let want = [
            format!("{:?}", want_fitness.to_bits()),
            c[5].into(),
            c[6].into(),
            format!("{stored:?}"),
            c[8].into(),
        ];
        if got != want {
            failures.push(format!("{}: got {got:?}\n   stored {want:?}", c[0]));
        }
        checked += 1;
    }
    assert_eq!(checked, 39);
    assert!(
        failures.is_empty(),
        "corrected results changed:\n{}",
        failures.join("\n")
    );
}
