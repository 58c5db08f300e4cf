//! Two rooms: fifteen waypoints through a bottom room, a hallway and a top room.
//!
//! `docs/spec/domains.md` section 3b. The pie slices point at the current
//! waypoint, except that invisible breadcrumbs keep them on the entrance;
//! the first collision ends the episode. MT and SPG use brain 0 in the
//! hallway band and brain 1 in the rooms.

use std::sync::OnceLock;

use super::geometry::{Point, Wall, WallGrid, episode_steps, euclid};
use super::maze_robot::{self, INITIAL_HEADING, MazeRobot, RADIUS};
use super::{Agent, Body, EnvOutcome, Recorder};
use crate::profile::Profile;

/// Time step (section 3b).
pub const DT: f64 = 0.1;
/// Episode duration: 2001 steps at dt 0.1 (section 1).
pub const DURATION: f64 = 200.0;
/// Start; also the template robot's position in `original` (section 3b).
pub const START: Point = (255.0, 693.0);
/// The waypoints in order: bottom room, entrance, six breadcrumbs, top room (section 3b).
pub const WAYPOINTS: [Point; 15] = [
    (171.0, 817.0),
    (398.0, 775.0),
    (204.0, 982.0),
    (399.0, 929.0),
    (254.0, 683.0),
    (254.0, 615.0),
    (349.0, 623.0),
    (352.0, 691.0),
    (459.0, 696.0),
    (460.0, 549.0),
    (403.0, 546.0),
    (393.0, 386.0),
    (212.0, 261.0),
    (205.0, 416.0),
    (447.0, 251.0),
];
/// Index of the entrance waypoint; the breadcrumbs follow it (section 3b).
pub const ENTRANCE: usize = 4;
/// Breadcrumbs are waypoints 5..=10 (section 3b).
pub const BREADCRUMBS: std::ops::RangeInclusive<usize> = 5..=10;
/// A waypoint is reached within this distance (section 3b).
pub const WAYPOINT_DISTANCE: f64 = 20.0;
/// Dmax of the score (section 3b).
pub const DMAX: f64 = 1209.338623046875;
/// The score's divisor: the code divides by 16, the paper's prose says 15 (section 3b).
pub const SCORE_DIVISOR: f64 = 16.0;
/// The hallway band for MT/SPG: brain 0 while `465 < y < 716` (section 3b).
pub const BAND: (f64, f64) = (465.0, 716.0);

/// The walls: the two rooms, then the hallway's 16 segments of `docs/spec/hallway.tsv` (section 3b).
// The hallway values are the spec's exact decimals (f32 values printed in full);
// they are kept digit for digit so that `grep` finds them in both places.
#[allow(clippy::excessive_precision)]
pub const WALLS: [Wall; 26] = [
    Wall::new(106.0, 716.0, 231.0, 716.0),
    Wall::new(277.0, 716.0, 585.0, 716.0),
    Wall::new(106.0, 1066.0, 106.0, 716.0),
    Wall::new(585.0, 1066.0, 585.0, 716.0),
    Wall::new(106.0, 1066.0, 585.0, 1066.0),
    Wall::new(106.0, 465.0, 370.0, 465.0),
    Wall::new(421.0, 466.0, 585.0, 466.0),
    Wall::new(106.0, 465.0, 106.0, 165.0),
    Wall::new(585.0, 466.0, 585.0, 166.0),
    Wall::new(106.0, 166.0, 585.0, 166.0),
    Wall::new(
        230.91975402832031,
        715.9591064453125,
        230.91975402832031,
        715.9591064453125,
    ),
    Wall::new(
        230.91975402832031,
        715.9591064453125,
        230.91975402832031,
        593.5992431640625,
    ),
    Wall::new(
        276.91970825195313,
        715.9591064453125,
        276.91970825195313,
        639.5992431640625,
    ),
    Wall::new(
        276.91970825195313,
        639.5992431640625,
        329.35964965820313,
        639.5992431640625,
    ),
    Wall::new(
        329.35964965820313,
        639.5992431640625,
        329.35964965820313,
        713.1990966796875,
    ),
    Wall::new(
        380.91946411132813,
        592.63916015625,
        380.91946411132813,
        592.63916015625,
    ),
    Wall::new(
        380.91946411132813,
        592.63916015625,
        380.91946411132813,
        592.63916015625,
    ),
    Wall::new(
        230.51966857910156,
        593.43914794921875,
        372.11947631835938,
        592.63916015625,
    ),
    Wall::new(
        372.11947631835938,
        592.63916015625,
        371.31948852539063,
        668.6390380859375,
    ),
    Wall::new(
        371.31948852539063,
        668.6390380859375,
        428.91940307617188,
        668.6390380859375,
    ),
    Wall::new(
        488.11932373046875,
        718.23895263671875,
        488.9193115234375,
        524.6392822265625,
    ),
    Wall::new(
        428.91940307617188,
        668.6390380859375,
        428.91940307617188,
        569.439208984375,
    ),
    Wall::new(
        488.9193115234375,
        524.6392822265625,
        424.11941528320313,
        523.03924560546875,
    ),
    Wall::new(
        424.11941528320313,
        523.03924560546875,
        420.91940307617188,
        465.4393310546875,
    ),
    Wall::new(
        428.91940307617188,
        569.439208984375,
        372.11947631835938,
        569.439208984375,
    ),
    Wall::new(
        372.11947631835938,
        569.439208984375,
        369.719482421875,
        464.63934326171875,
    ),
];

/// The pie-slice goal while n waypoints are reached: the waypoint, the
/// entrance while a breadcrumb is next, waypoint 0 after the last.
pub fn pie_goal(n: usize) -> Point {
    if n >= WAYPOINTS.len() {
        WAYPOINTS[0]
    } else if BREADCRUMBS.contains(&n) {
        WAYPOINTS[ENTRANCE]
    } else {
        WAYPOINTS[n]
    }
}

fn in_band(y: f64) -> bool {
    BAND.0 < y && y < BAND.1
}

/// The walls, culled per cell.
fn walls() -> &'static WallGrid {
    static GRID: OnceLock<WallGrid> = OnceLock::new();
    GRID.get_or_init(|| maze_robot::grid(&WALLS))
}

/// Runs the episode.
pub fn run<P: Profile, A: Agent<P::Net>>(agents: &mut [A], record: bool) -> EnvOutcome {
    let robot = MazeRobot::new::<P>(DT);
    let mut body = Body::at(START, INITIAL_HEADING);
    let agent = &mut agents[0];
    agent.reset();
    let mut recorder = Recorder::new(record);
    let max_steps = episode_steps(DURATION, DT);
    let mut n = 0usize;
    // The original's brain counter (section 3b).
    let mut counter = 0usize;
    let mut steps = 0;
    for step in 1..=max_steps {
        steps = step;
        let target = match P::first_step_pie_target(true) {
            Some(t) if step == 1 => t,
            _ => pie_goal(n),
        };
        let task_brain = if P::TWO_ROOMS_COUNTER {
            counter
        } else {
            usize::from(!in_band(body.y))
        };
        // 1. sense, 2. think, 3. act
        robot.sense::<P>(&mut body, walls(), target, agent.inputs_mut());
        let acting = agent.think(task_brain, &body);
        robot.act::<P>(&mut body, agent.actions(acting));
        // 4, 5. move and collide
        let collided = body.advance(robot.dt_move, walls(), RADIUS);
        recorder.record(std::slice::from_ref(&body), &[acting]);
        if P::TWO_ROOMS_COUNTER {
            counter = if counter == 1 && in_band(body.y) {
                0
            } else {
                1
            };
        }
        // 6. fitness: at most one waypoint per step
        if n < WAYPOINTS.len() && P::within(euclid(body.pos(), WAYPOINTS[n]), WAYPOINT_DISTANCE) {
            n += 1;
        }
        if collided {
            break;
        }
    }
    let score = if n >= WAYPOINTS.len() {
        1.0
    } else {
        let from = if P::DISTANCE_FROM_TEMPLATE {
            START
        } else {
            body.pos()
        };
        P::two_rooms_score(n as u32, euclid(from, pie_goal(n)), DMAX, SCORE_DIVISOR)
    };
    recorder.finish(
        score,
        steps,
        std::slice::from_ref(&body),
        std::slice::from_ref(agent),
    )
}
