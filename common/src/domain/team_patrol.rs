//! Team patrol: three robots visit W, N and E, then return home after the signal.
//!
//! `docs/spec/domains.md` section 2a. All robots share one genome; robot r's
//! brains are decoded with z = r - 1. Fitness is sampled every 30 steps:
//! before the signal it rewards having some robot near each target; from the
//! signal sample on it rewards each robot's return towards home.

use super::geometry::{Point, episode_steps, euclid, manhattan};
use super::patrol::{DT, EAST, HOME, NORTH, PatrolRobot, RADIUS, RANGEFINDERS, WEST, plus_maze};
use super::{Agent, Body, EnvOutcome, Recorder};
use crate::names::Arbitration;
use crate::profile::{Profile, Scalar};

/// Robots in the team (section 2a).
pub const ROBOTS: usize = 3;
/// Episode duration in seconds: 1364 steps at dt 0.033 (section 1).
pub const DURATION: f64 = 45.0;
/// x of every robot's start (section 2a).
pub const START_X: f64 = 93.50375;
/// y of robot 0's start (section 2a).
pub const START_Y: f64 = 118.11;
/// Spacing of the starts down the south arm (section 2a).
pub const START_SPACING: f64 = 30.0;
/// The signal is given at the first sample with `step * dt` above this (section 2a).
pub const SIGNAL_TIME: f64 = 22.5;
/// A target counts as visited by a robot within this Manhattan distance (section 2a).
pub const VISIT_DISTANCE: f64 = 10.0;
/// Scale of the partial visit reward `(110 - manh) / 110` (section 2a).
pub const VISIT_SCALE: f64 = 110.0;
/// allClose: every target has a robot closer than this Manhattan distance (section 2a).
pub const CLOSE_DISTANCE: f64 = 15.0;
/// Divisor of the return reward `(orig - manh(r, H)) / 167` (section 2a).
pub const RETURN_SCALE: f64 = 167.0;
/// A robot has moved home when it gained at least this much (section 2a).
pub const MOVED_DISTANCE: f64 = 5.0;
/// The visit rewards are divided by this unless allClose and moved (section 2a).
pub const VISIT_PENALTY: f64 = 10.0;
/// The return rewards are divided by this unless allClose (section 2a).
pub const RETURN_PENALTY: f64 = 100.0;
/// The fitness sum starts at this (section 2a).
pub const FITNESS_BASE: f64 = 1e-6;
/// Substrate index of the signal input, after the rangefinders.
pub const SIGNAL_INPUT: usize = RANGEFINDERS;

/// The targets in fitness order W, N, E.
pub const TARGETS: [Point; 3] = [WEST, NORTH, EAST];

/// Fitness samples every floor(1/dt) = 30 steps (section 2a).
pub fn sample_interval() -> u32 {
    (1.0 / DT).floor() as u32
}

/// Runs the episode. `signal_input`: whether the substrate has the signal
/// input (1M, 2M, 3M, MM); otherwise the task division switches brains.
pub fn run<P: Profile, A: Agent<P::Net>>(
    agents: &mut [A],
    arbitration: Arbitration,
    signal_input: bool,
    record: bool,
) -> EnvOutcome {
    let robot = PatrolRobot::new::<P>();
    let mut bodies: Vec<Body> = (0..ROBOTS)
        .map(|r| {
            Body::at(
                P::team_start(r, START_X, START_Y, START_SPACING),
                robot.heading,
            )
        })
        .collect();
    agents.iter_mut().for_each(A::reset);
    let mut recorder = Recorder::new(record);
    let steps = episode_steps(DURATION, DT);
    let interval = sample_interval();

    let mut signal = false;
    let mut visit = [0.0f64; 3];
    let mut ret = [0.0f64; ROBOTS];
    let mut orig = [0.0f64; ROBOTS];
    let mut recorded_heading = [0.0f64; ROBOTS];
    let mut turned = [false; ROBOTS];
    let mut all_close = false;
    let mut acting = [0usize; ROBOTS];

    for step in 1..=steps {
        let task_brain = usize::from(signal);
        // 1. sense
        for (agent, body) in agents.iter_mut().zip(bodies.iter_mut()) {
            let inputs = agent.inputs_mut();
            robot.sense(body, inputs);
            if signal_input {
                inputs[SIGNAL_INPUT] = if signal { P::Net::ONE } else { P::Net::ZERO };
            }
        }
        // 2. think
        for ((a, agent), body) in acting.iter_mut().zip(agents.iter_mut()).zip(&bodies) {
            *a = agent.think(task_brain, body);
        }
        // 3. act
        for r in 0..ROBOTS {
            let outputs = if arbitration == Arbitration::Preference {
                team_outputs::<P, A>(agents, acting[r], r)
            } else {
                agents[r].actions(acting[r])
            };
            robot.act::<P>(&mut bodies[r], outputs, &agents[r].inputs()[..RANGEFINDERS]);
        }
        // 4, 5. move and collide
        for body in bodies.iter_mut() {
            body.advance(robot.dt_move, plus_maze(), RADIUS);
        }
        recorder.record(&bodies, &acting);
        // 6. fitness
        if step % interval == 0 {
            if !signal {
                if step as f64 * DT > SIGNAL_TIME {
                    signal = true;
                    for (r, b) in bodies.iter().enumerate() {
                        orig[r] = euclid(b.pos(), HOME);
                        recorded_heading[r] = b.h;
                    }
                    all_close = TARGETS.iter().all(|&p| {
                        bodies
                            .iter()
                            .any(|b| manhattan(p, b.pos()) < CLOSE_DISTANCE)
                    });
                } else {
                    for (i, &p) in TARGETS.iter().enumerate() {
                        visit[i] += visit_reward(p, &bodies);
                    }
                }
            }
            if signal {
                for (r, b) in bodies.iter().enumerate() {
                    if b.h != recorded_heading[r] {
                        turned[r] = true;
                    }
                    ret[r] += f64::max(0.0, (orig[r] - manhattan(b.pos(), HOME)) / RETURN_SCALE);
                }
            }
        }
    }

    let moved = (0..ROBOTS)
        .all(|r| turned[r] || orig[r] - manhattan(bodies[r].pos(), HOME) >= MOVED_DISTANCE);
    let visit_final = |i: usize| {
        if all_close && moved {
            visit[i]
        } else {
            visit[i] / VISIT_PENALTY
        }
    };
    let ret_final = |r: usize| {
        if all_close {
            ret[r]
        } else {
            ret[r] / RETURN_PENALTY
        }
    };
    let fitness = FITNESS_BASE
        + visit_final(0)
        + ret_final(0)
        + visit_final(1)
        + ret_final(1)
        + visit_final(2)
        + ret_final(2);
    recorder.finish(fitness, steps, &bodies, agents)
}

/// `g_p`: 1 if some robot is within the visit distance of p, else the best
/// partial reward `max(0, max_r (110 - manh) / 110)`.
fn visit_reward(p: Point, bodies: &[Body]) -> f64 {
    if bodies
        .iter()
        .any(|b| manhattan(p, b.pos()) <= VISIT_DISTANCE)
    {
        return 1.0;
    }
    let best = bodies
        .iter()
        .map(|b| (VISIT_SCALE - manhattan(p, b.pos())) / VISIT_SCALE)
        .fold(f64::NEG_INFINITY, f64::max);
    f64::max(0.0, best)
}

/// Robot r's action outputs under preference arbitration: `V_m[stride*r + k]`,
/// V_m = [left, forward, right, preference] of every robot's brain m (section 2a).
fn team_outputs<P: Profile, A: Agent<P::Net>>(agents: &[A], m: usize, r: usize) -> [P::Net; 3] {
    let at = |k: usize| {
        let i = P::TEAM_OUTPUT_STRIDE * r + k;
        agents[i / 4].value(m, i % 4)
    };
    [at(0), at(1), at(2)]
}
