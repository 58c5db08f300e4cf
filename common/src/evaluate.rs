//! `evaluate(genome, domain, method, profile) -> Evaluation`: decode, simulate, score.
//!
//! A pure function: the same inputs give the same bits in any process
//! (`docs/spec/domains.md` section 1). The profile is chosen at run time and
//! dispatched once to a monomorphised core.

use serde::{Deserialize, Serialize};

use crate::cppn::Cppn;
use crate::domain::{Agent, EnvOutcome, Mind, dual_task, lone_patrol, team_patrol, two_rooms};
use crate::genome::{Genome, GenomeError};
use crate::names::{Domain, Method, ProfileKind};
use crate::profile::{Corrected, Original, Profile};
use crate::substrate::{Decoder, Layout, has_signal_input};

/// Fitness below this (or NaN) is clamped to it by the evaluation (`docs/spec/domains.md` section 1).
pub const MIN_FITNESS: f64 = 1e-7;

/// The outcome of one evaluation (the JSON object of `worker eval`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The fitness, finite and at least 1e-7.
    pub fitness: f64,
    /// Score per environment.
    pub per_env: Vec<f64>,
    /// Per robot, steps per brain, summed over environments.
    pub brain_steps: Vec<Vec<u64>>,
    /// Collisions of every robot in every environment.
    pub collisions: u64,
    /// Robot-steps simulated.
    pub robot_steps: u64,
    /// Per environment: score, steps, per robot outcome, optional trajectory.
    pub envs: Vec<EnvOutcome>,
}

impl Evaluation {
    /// Brains that acted in at least `min_share` of all robots' steps
    /// (0.0: in at least one step); see [`brains_used`].
    pub fn brains_used(&self, min_share: f64) -> usize {
        brains_used(&self.brain_steps, min_share)
    }
}

/// Brains (by index) whose steps, summed over every robot, are at least
/// `min_share` of all robot-steps and more than zero: `0.0` counts the
/// brains that acted in at least one step, `0.05` those that acted in at
/// least 5% of them (the paper's brains-used analysis).
pub fn brains_used<R: AsRef<[u64]>>(brain_steps: &[R], min_share: f64) -> usize {
    let brains = brain_steps
        .iter()
        .map(|r| r.as_ref().len())
        .max()
        .unwrap_or(0);
    let total: u64 = brain_steps.iter().flat_map(|r| r.as_ref()).sum();
    (0..brains)
        .filter(|&b| {
            let steps: u64 = brain_steps.iter().filter_map(|r| r.as_ref().get(b)).sum();
            steps > 0 && steps as f64 >= min_share * total as f64
        })
        .count()
}

/// Why a genome cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// The genome does not fit the domain and method.
    #[error(transparent)]
    Genome(#[from] GenomeError),
}

/// Evaluates a genome; `trajectory` also records per-step poses.
pub fn evaluate(
    genome: &Genome,
    domain: Domain,
    method: Method,
    profile: ProfileKind,
    trajectory: bool,
) -> Result<Evaluation, EvalError> {
    genome.validate_for(domain, method)?;
    Ok(match profile {
        ProfileKind::Corrected => evaluate_with::<Corrected>(genome, domain, method, trajectory),
        ProfileKind::Original => evaluate_with::<Original>(genome, domain, method, trajectory),
    })
}

/// The brains of every robot, decoded from shared CPPN queries.
#[inline(never)]
pub fn build_minds<P: Profile>(
    genome: &Genome,
    domain: Domain,
    method: Method,
) -> Vec<Mind<P::Net>> {
    let layout = Layout::new::<P>(domain, method);
    let inputs = layout.inputs.len();
    let mut decoder = Decoder::new(layout, Cppn::new(genome), method.outputs_per_module());
    let modules: Vec<usize> = (0..genome.modules()).collect();
    (0..domain.robots())
        .map(|r| {
            let z = if domain.has_z_input() {
                r as f64 - 1.0
            } else {
                0.0
            };
            let brains = if method.has_s_input() {
                domain
                    .spg_s_values()
                    .iter()
                    .flat_map(|&s| decoder.decode(&[0], z, s))
                    .collect()
            } else {
                decoder.decode(&modules, z, 0.0)
            };
            Mind::new(brains, inputs, method.arbitration())
        })
        .collect()
}

/// Runs the domain's environments on already-built agents: usually the
/// [`Mind`]s of [`build_minds`]; scripted controllers fit too.
#[inline(never)]
pub fn simulate<P: Profile, A: Agent<P::Net>>(
    agents: &mut [A],
    domain: Domain,
    method: Method,
    record: bool,
) -> Vec<EnvOutcome> {
    match domain {
        Domain::TeamPatrol => vec![team_patrol::run::<P, A>(
            agents,
            method.arbitration(),
            has_signal_input(domain, method),
            record,
        )],
        Domain::LonePatrol => vec![lone_patrol::run::<P, A>(agents, record)],
        Domain::DualTask => dual_task::run::<P, A>(agents, record),
        Domain::TwoRooms => vec![two_rooms::run::<P, A>(agents, record)],
    }
}

fn evaluate_with<P: Profile>(
    genome: &Genome,
    domain: Domain,
    method: Method,
    record: bool,
) -> Evaluation {
    let mut minds = build_minds::<P>(genome, domain, method);
    let envs = simulate::<P, _>(&mut minds, domain, method, record);
    summarise(envs)
}

/// Combines environment outcomes into the evaluation: the fitness is the
/// mean of the environment scores (the dual task's `(hallway + foraging) / 2`,
/// otherwise the one score), then the 1e-7 clamp.
pub fn summarise(envs: Vec<EnvOutcome>) -> Evaluation {
    let raw = match envs.as_slice() {
        [one] => one.score,
        [a, b] => (a.score + b.score) / 2.0,
        _ => unreachable!("every domain has one or two environments"),
    };
    let fitness = if raw >= MIN_FITNESS { raw } else { MIN_FITNESS };
    let robots = envs[0].robots.len();
    let brain_steps = (0..robots)
        .map(|r| {
            let n = envs[0].robots[r].brain_steps.len();
            (0..n)
                .map(|b| envs.iter().map(|e| e.robots[r].brain_steps[b]).sum())
                .collect()
        })
        .collect();
    Evaluation {
        fitness,
        per_env: envs.iter().map(|e| e.score).collect(),
        brain_steps,
        collisions: envs
            .iter()
            .flat_map(|e| &e.robots)
            .map(|r| r.collisions)
            .sum(),
        robot_steps: envs
            .iter()
            .map(|e| e.steps as u64 * e.robots.len() as u64)
            .sum(),
        envs,
    }
}
