//! Lone patrol: one robot visits W, E and N in order, then returns home.
//!
//! `docs/spec/domains.md` section 2b. Every step adds 1 per reached target plus
//! a distance reward towards the first unreached one, so finishing early
//! pays. MT and SPG switch brains per leg (W -> 1, E -> 2, N -> 1).

use super::geometry::{Point, episode_steps, euclid, manhattan};
use super::patrol::{DT, EAST, HOME, NORTH, PatrolRobot, RADIUS, RANGEFINDERS, WEST, plus_maze};
use super::{Agent, Body, EnvOutcome, Recorder};

/// Episode duration in seconds: 2425 steps at dt 0.033 (section 1).
pub const DURATION: f64 = 80.0;
/// Divisor of the distance reward `1 - manh / 300` (section 2b).
pub const DISTANCE_SCALE: f64 = 300.0;
/// A target is reached within this Euclidean distance (section 2b).
pub const REACH_DISTANCE: f64 = 10.0;
/// The targets in order: W, E, N, then home (section 2b).
pub const TARGETS: [Point; 4] = [WEST, EAST, NORTH, HOME];
/// The brain each reached target switches to, effective next step (section 2b):
/// W -> 1, E -> 2, N -> 1.
pub const LEG_BRAIN: [usize; 3] = [1, 2, 1];
/// Index of N in `TARGETS`.
const N_INDEX: usize = 2;
/// Index of H in `TARGETS`.
const H_INDEX: usize = 3;

/// Runs the episode for one robot.
pub fn run<P: crate::profile::Profile, A: Agent<P::Net>>(
    agents: &mut [A],
    record: bool,
) -> EnvOutcome {
    let robot = PatrolRobot::new::<P>();
    let mut body = Body::at(HOME, robot.heading);
    let agent = &mut agents[0];
    agent.reset();
    let mut recorder = Recorder::new(record);
    let steps = episode_steps(DURATION, DT);
    let mut fitness = 0.0f64;
    let mut reached = [false; 4];
    let mut task_brain = 0;

    for _ in 1..=steps {
        // 1. sense
        robot.sense(&mut body, agent.inputs_mut());
        // 2. think
        let acting = agent.think(task_brain, &body);
        // 3. act
        let outputs = agent.actions(acting);
        robot.act::<P>(&mut body, outputs, &agent.inputs()[..RANGEFINDERS]);
        // 4, 5. move and collide
        body.advance(robot.dt_move, plus_maze(), RADIUS);
        recorder.record(std::slice::from_ref(&body), &[acting]);
        // 6. fitness: first the increment ...
        for (t, &target) in TARGETS.iter().enumerate() {
            if reached[t] {
                fitness += 1.0;
            } else {
                fitness += 1.0 - manhattan(body.pos(), target) / DISTANCE_SCALE;
                break;
            }
        }
        // ... then the reach test.
        if !reached[H_INDEX] {
            if let Some(t) = (0..=N_INDEX).find(|&t| !reached[t])
                && euclid(body.pos(), TARGETS[t]) < REACH_DISTANCE
            {
                reached[t] = true;
                task_brain = LEG_BRAIN[t];
            }
            if reached[N_INDEX] && euclid(body.pos(), HOME) < REACH_DISTANCE {
                reached[H_INDEX] = true;
            }
        }
    }
    recorder.finish(
        fitness,
        steps,
        std::slice::from_ref(&body),
        std::slice::from_ref(agent),
    )
}
