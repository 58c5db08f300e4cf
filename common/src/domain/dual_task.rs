//! Dual task: a hallway to navigate and a field to forage, fitness averaged.
//!
//! `docs/spec/domains.md` section 3a. Two environments of 225 steps at dt 0.2,
//! the whole brain state cleared between them; collisions never end an
//! environment. MT and SPG use brain 0 in the hallway and brain 1 in foraging.

use std::sync::OnceLock;

use super::geometry::{Point, Wall, WallGrid, episode_steps, euclid};
use super::maze_robot::{self, INITIAL_HEADING, MazeRobot, RADIUS};
use super::{Agent, Body, EnvOutcome, Recorder};
use crate::profile::Profile;

/// Time step (section 3a).
pub const DT: f64 = 0.2;
/// Duration of each environment: 225 steps at dt 0.2 (section 1).
pub const DURATION: f64 = 45.0;
/// The hallway's walls (section 3a).
pub const HALLWAY: [Wall; 9] = [
    Wall::new(231.0, 416.0, 285.0, 417.0),
    Wall::new(277.0, 417.0, 277.0, 340.0),
    Wall::new(277.0, 340.0, 371.0, 341.0),
    Wall::new(230.0, 294.0, 369.0, 295.0),
    Wall::new(371.0, 341.0, 419.0, 341.0),
    Wall::new(230.0, 294.0, 231.0, 426.0),
    Wall::new(369.0, 295.0, 370.0, 165.0),
    Wall::new(370.0, 165.0, 421.0, 166.0),
    Wall::new(421.0, 166.0, 419.0, 341.0),
];
/// Hallway start; also the template robot's position in `original` (section 3a).
pub const HALLWAY_START: Point = (255.0, 393.0);
/// Hallway goal (section 3a).
pub const HALLWAY_GOAL: Point = (394.0, 184.0);
/// The goal is reached within this distance (section 3a).
pub const GOAL_DISTANCE: f64 = 20.0;
/// Hallway score without reaching the goal: `1 - d_end / 650` (section 3a).
pub const HALLWAY_SCALE: f64 = 650.0;
/// Foraging start (section 3a).
pub const FORAGING_START: Point = (297.0, 604.0);
/// The food items, collected in order (section 3a).
pub const FOOD: [Point; 4] = [
    (171.0, 517.0),
    (398.0, 475.0),
    (204.0, 682.0),
    (399.0, 629.0),
];
/// An item is collected within this distance (section 3a).
pub const FOOD_DISTANCE: f64 = 20.0;
/// Dmax of the foraging score (section 3a).
pub const FORAGING_DMAX: f64 = 593.2461547851562;

/// The hallway's walls, culled per cell.
fn hallway_walls() -> &'static WallGrid {
    static GRID: OnceLock<WallGrid> = OnceLock::new();
    GRID.get_or_init(|| maze_robot::grid(&HALLWAY))
}

/// The foraging arena: no walls.
fn no_walls() -> &'static WallGrid {
    static GRID: OnceLock<WallGrid> = OnceLock::new();
    GRID.get_or_init(|| maze_robot::grid(&[]))
}

/// Runs both environments: the hallway, then foraging.
pub fn run<P: Profile, A: Agent<P::Net>>(agents: &mut [A], record: bool) -> Vec<EnvOutcome> {
    let robot = MazeRobot::new::<P>(DT);
    vec![
        hallway::<P, A>(&robot, &mut agents[0], record),
        foraging::<P, A>(&robot, &mut agents[0], record),
    ]
}

fn hallway<P: Profile, A: Agent<P::Net>>(
    robot: &MazeRobot,
    agent: &mut A,
    record: bool,
) -> EnvOutcome {
    let mut body = Body::at(HALLWAY_START, INITIAL_HEADING);
    agent.reset();
    let mut recorder = Recorder::new(record);
    let steps = episode_steps(DURATION, DT);
    let mut reached = false;
    for step in 1..=steps {
        let target = match P::first_step_pie_target(false) {
            Some(t) if step == 1 => t,
            _ if P::HALLWAY_PIE_AT_FOOD => FOOD[0],
            _ => HALLWAY_GOAL,
        };
        // 1. sense, 2. think, 3. act
        robot.sense::<P>(&mut body, hallway_walls(), target, agent.inputs_mut());
        let acting = agent.think(0, &body);
        robot.act::<P>(&mut body, agent.actions(acting));
        // 4, 5. move and collide
        body.advance(robot.dt_move, hallway_walls(), RADIUS);
        recorder.record(std::slice::from_ref(&body), &[acting]);
        // 6. fitness
        if euclid(body.pos(), HALLWAY_GOAL) < GOAL_DISTANCE {
            reached = true;
        }
    }
    let score = if reached {
        1.0
    } else {
        1.0 - euclid(body.pos(), HALLWAY_GOAL) / HALLWAY_SCALE
    };
    recorder.finish(
        floor_negative::<P>(score),
        steps,
        std::slice::from_ref(&body),
        std::slice::from_ref(agent),
    )
}

fn foraging<P: Profile, A: Agent<P::Net>>(
    robot: &MazeRobot,
    agent: &mut A,
    record: bool,
) -> EnvOutcome {
    let mut body = Body::at(FORAGING_START, INITIAL_HEADING);
    agent.reset();
    let mut recorder = Recorder::new(record);
    let steps = episode_steps(DURATION, DT);
    let mut n = 0u32;
    for step in 1..=steps {
        let next = FOOD[n as usize % FOOD.len()];
        let target = match P::first_step_pie_target(false) {
            Some(t) if step == 1 => t,
            _ => next,
        };
        let task_brain = if step == 1 && !P::FORAGING_BRAIN_FROM_FIRST_STEP {
            0
        } else {
            1
        };
        // 1. sense, 2. think, 3. act
        robot.sense::<P>(&mut body, no_walls(), target, agent.inputs_mut());
        let acting = agent.think(task_brain, &body);
        robot.act::<P>(&mut body, agent.actions(acting));
        // 4, 5. move (no walls)
        body.advance(robot.dt_move, no_walls(), RADIUS);
        recorder.record(std::slice::from_ref(&body), &[acting]);
        // 6. fitness: at most one item per step
        if P::within(euclid(body.pos(), next), FOOD_DISTANCE) {
            n += 1;
        }
    }
    let score = if n as usize >= FOOD.len() {
        1.0
    } else {
        let from = if P::DISTANCE_FROM_TEMPLATE {
            HALLWAY_START
        } else {
            body.pos()
        };
        let d = euclid(from, FOOD[n as usize % FOOD.len()]);
        P::foraging_score(n, d, FORAGING_DMAX, FOOD.len() as f64)
    };
    recorder.finish(
        floor_negative::<P>(score),
        steps,
        std::slice::from_ref(&body),
        std::slice::from_ref(agent),
    )
}

/// A negative environment score is replaced by the profile's floor (section 3a).
fn floor_negative<P: Profile>(score: f64) -> f64 {
    if score < 0.0 {
        P::NEGATIVE_SCORE_FLOOR
    } else {
        score
    }
}
