//! `worker bench`: evaluation speed on deterministic sample genomes, per domain and method.
//!
//! Each genome is decoded (CPPN queries into brains) and simulated; the two
//! phases are timed apart so the decode share is visible. Single-threaded:
//! the figures are per core.

use std::time::{Duration, Instant};

use common::evaluate::{build_minds, simulate, summarise};
use common::profile::{Corrected, Original, Profile};
use common::sample::sample_genome;
use common::{Domain, Method, ProfileKind};
use serde::Serialize;

/// One row of the benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    /// Domain.
    pub domain: Domain,
    /// Method.
    pub method: Method,
    /// Profile.
    pub profile: ProfileKind,
    /// Genomes evaluated.
    pub genomes: usize,
    /// Evaluations per second.
    pub evaluations_per_second: f64,
    /// Robot-steps simulated.
    pub robot_steps: u64,
    /// Robot-steps per second.
    pub robot_steps_per_second: f64,
    /// Nanoseconds per robot-step (decode included).
    pub ns_per_robot_step: f64,
    /// Share of the time spent decoding.
    pub decode_share: f64,
    /// Mean fitness (a check that the work was real).
    pub mean_fitness: f64,
    /// The SIMD lane path evaluation ran on (`avx512`, `avx2`, `portable`;
    /// `MBH_LANES` picks it, AVX2 by default); every path gives the same bits.
    pub lanes: &'static str,
}

/// Hidden neurons of the i-th bench genome: 0 to 3, as in early evolution.
fn hidden_of(i: usize) -> usize {
    i % 4
}

fn run<P: Profile>(domain: Domain, method: Method, genomes: usize, seed: u64) -> BenchRow {
    let set: Vec<_> = (0..genomes)
        .map(|i| sample_genome(domain, method, seed + i as u64, hidden_of(i)))
        .collect();
    let (mut decode, mut total) = (Duration::ZERO, Duration::ZERO);
    let (mut robot_steps, mut fitness) = (0u64, 0.0);
    for g in &set {
        let t0 = Instant::now();
        let mut minds = build_minds::<P>(g, domain, method);
        let t1 = Instant::now();
        let e = summarise(simulate::<P, _>(&mut minds, domain, method, false));
        let t2 = Instant::now();
        decode += t1 - t0;
        total += t2 - t0;
        robot_steps += e.robot_steps;
        fitness += e.fitness;
    }
    let secs = total.as_secs_f64();
    BenchRow {
        domain,
        method,
        profile: P::KIND,
        genomes,
        evaluations_per_second: genomes as f64 / secs,
        robot_steps,
        robot_steps_per_second: robot_steps as f64 / secs,
        ns_per_robot_step: secs * 1e9 / robot_steps as f64,
        decode_share: decode.as_secs_f64() / secs,
        mean_fitness: fitness / genomes as f64,
        lanes: common::math::lanes::Path::detect_arithmetic().as_str(),
    }
}

/// Benchmarks one domain and method.
pub fn bench(
    domain: Domain,
    method: Method,
    profile: ProfileKind,
    genomes: usize,
    seed: u64,
) -> BenchRow {
    match profile {
        ProfileKind::Corrected => run::<Corrected>(domain, method, genomes, seed),
        ProfileKind::Original => run::<Original>(domain, method, genomes, seed),
    }
}

/// A human-readable table of rows.
pub fn table(rows: &[BenchRow]) -> String {
    let mut s = format!(
        "{:<12} {:<4} {:<9} {:>7} {:>10} {:>14} {:>11} {:>7} {:>9}\n",
        "domain",
        "meth",
        "profile",
        "genomes",
        "evals/s",
        "robot-steps/s",
        "ns/r-step",
        "decode",
        "lanes"
    );
    for r in rows {
        s += &format!(
            "{:<12} {:<4} {:<9} {:>7} {:>10.1} {:>14.3e} {:>11.1} {:>6.1}% {:>9}\n",
            r.domain.as_str(),
            r.method.as_str(),
            r.profile.as_str(),
            r.genomes,
            r.evaluations_per_second,
            r.robot_steps_per_second,
            r.ns_per_robot_step,
            r.decode_share * 100.0,
            r.lanes
        );
    }
    s
}
