//! The checks of `docs/spec/domains.md` section 6, in both profiles: walls hold,
//! a hand-computed rangefinder reading, scripted waypoint followers reach
//! their scores through the robots' own effectors, and a robot that does
//! not move gets the closed-form score.

use common::domain::geometry::{Point, Wall, euclid, manhattan};
use common::domain::maze_robot::{self, MazeRobot};
use common::domain::patrol::{self, EAST, HOME, NORTH, PatrolRobot, WEST};
use common::domain::{Body, EnvOutcome, dual_task, team_patrol, two_rooms};
use common::evaluate::{Evaluation, simulate, summarise};
use common::profile::{Corrected, Original, Profile};
use common::scripted::{Drive, Follower, Legs, Spinner};
use common::{Domain, Method};
use nalgebra::Point2;
use parry2d_f64::query::PointQuery;
use parry2d_f64::shape::Segment;

/// The centre of the plus maze, on the arms' centre lines.
const CENTRE: Point = (93.50375, 93.50375);

fn patrol_follower<P: Profile>(paths: Vec<Vec<Point>>, legs: Legs) -> Follower<P::Net> {
    let tau = PatrolRobot::new::<P>().tau;
    Follower::new(paths, legs, Drive::Patrol { tau }, 3.0, 7)
}

fn maze_follower<P: Profile>(paths: Vec<Vec<Point>>, dt: f64, tolerance: f64) -> Follower<P::Net> {
    Follower::new(
        paths,
        Legs::ByEnvironment,
        Drive::Maze {
            max_turn: maze_robot::TURN_GAIN * dt,
        },
        tolerance,
        9,
    )
}

fn run<P: Profile, A: common::domain::Agent<P::Net>>(
    agents: &mut [A],
    domain: Domain,
    record: bool,
) -> Evaluation {
    // Method 1M: single arbitration; the followers ignore it.
    summarise(simulate::<P, A>(agents, domain, Method::OneModule, record))
}

/// Distance from p to the nearest wall, by parry2d-f64 (independent of the simulation's formulas).
fn clearance(walls: &[Wall], p: Point) -> f64 {
    walls
        .iter()
        .map(|w| {
            Segment::new(Point2::new(w.a.0, w.a.1), Point2::new(w.b.0, w.b.1))
                .distance_to_local_point(&Point2::new(p.0, p.1), true)
        })
        .fold(f64::INFINITY, f64::min)
}

fn assert_clear(env: &EnvOutcome, walls: &[Wall], radius: f64) {
    for (i, s) in env.trajectory.as_ref().unwrap().iter().enumerate() {
        for pose in &s.poses {
            let c = clearance(walls, (pose[0], pose[1]));
            assert!(
                c >= radius,
                "step {}: centre {:?} is {c} from a wall (radius {radius})",
                i + 1,
                pose
            );
        }
    }
}

fn lone_patrol_follower_reaches_all_four<P: Profile>() {
    let w = (14.0, 93.50375);
    let e = (173.0, 93.50375);
    let n = (93.50375, 14.0);
    let path = vec![CENTRE, w, e, CENTRE, n, HOME];
    let mut f = [patrol_follower::<P>(vec![path], Legs::ByEnvironment)];
    let ev = run::<P, _>(&mut f, Domain::LonePatrol, true);
    let env = &ev.envs[0];
    // All four targets reached: after H every step adds exactly 4.
    let traj = env.trajectory.as_ref().unwrap();
    assert!(
        euclid(
            (
                traj[traj.len() - 1].poses[0][0],
                traj[traj.len() - 1].poses[0][1]
            ),
            HOME
        ) < 10.0
    );
    assert!(ev.fitness > 5500.0, "fitness {}", ev.fitness);
    assert!(ev.fitness < 6000.0, "fitness {}", ev.fitness);
    // MT's legs: W -> brain 1, E -> brain 2, N -> brain 1, effective next step.
    let brains: Vec<u32> = traj.iter().map(|s| s.brains[0]).collect();
    let first = |target: Point| {
        traj.iter()
            .position(|s| euclid((s.poses[0][0], s.poses[0][1]), target) < 10.0)
            .unwrap()
    };
    let (tw, te, tn) = (first(WEST), first(EAST), first(NORTH));
    assert!(tw < te && te < tn);
    assert!(brains[..=tw].iter().all(|&b| b == 0));
    assert!(brains[tw + 1..=te].iter().all(|&b| b == 1));
    assert!(brains[te + 1..=tn].iter().all(|&b| b == 2));
    assert!(brains[tn + 1..].iter().all(|&b| b == 1));
    assert_eq!(ev.collisions, 0);
    assert_clear(env, &patrol::PLUS_MAZE, patrol::RADIUS);
}

#[test]
fn lone_patrol_waypoint_follower_reaches_all_four_targets() {
    lone_patrol_follower_reaches_all_four::<Corrected>();
    lone_patrol_follower_reaches_all_four::<Original>();
}

fn team_patrol_follower<P: Profile>() -> Evaluation {
    let go = [(14.0, 93.50375), (93.50375, 14.0), (173.0, 93.50375)];
    let mut team: Vec<_> = go
        .iter()
        .map(|&t| patrol_follower::<P>(vec![vec![CENTRE, t], vec![CENTRE, HOME]], Legs::ByTask))
        .collect();
    run::<P, _>(&mut team, Domain::TeamPatrol, true)
}

#[test]
fn team_patrol_waypoint_followers_are_all_close_and_moved() {
    for ev in [
        team_patrol_follower::<Corrected>(),
        team_patrol_follower::<Original>(),
    ] {
        // Only allClose and moved keep the rewards undivided; about 63.
        assert!(
            ev.fitness > 55.0 && ev.fitness < 70.0,
            "fitness {}",
            ev.fitness
        );
        // The signal switch: brain 0 to step 690, brain 1 from 691, every robot.
        for r in 0..3 {
            assert_eq!(ev.brain_steps[r], vec![690, 674]);
        }
        assert_eq!(ev.collisions, 0);
        assert_clear(&ev.envs[0], &patrol::PLUS_MAZE, patrol::RADIUS);
    }
}

fn dual_task_follower<P: Profile>() -> Evaluation {
    let hallway = vec![(254.0, 317.0), (395.0, 317.0), dual_task::HALLWAY_GOAL];
    let foraging = dual_task::FOOD.to_vec();
    let mut f = [maze_follower::<P>(
        vec![hallway, foraging],
        dual_task::DT,
        5.0,
    )];
    run::<P, _>(&mut f, Domain::DualTask, true)
}

#[test]
fn dual_task_waypoint_follower_scores_one() {
    for (ev, original) in [
        (dual_task_follower::<Corrected>(), false),
        (dual_task_follower::<Original>(), true),
    ] {
        assert_eq!(ev.per_env, vec![1.0, 1.0]);
        assert_eq!(ev.fitness, 1.0);
        assert_eq!(
            ev.envs.iter().map(|e| e.steps).collect::<Vec<_>>(),
            vec![225, 225]
        );
        assert_clear(&ev.envs[0], &dual_task::HALLWAY, maze_robot::RADIUS);
        // MT/SPG: brain 0 in the hallway, brain 1 in foraging (original: from the second step).
        assert_eq!(ev.envs[0].robots[0].brain_steps, vec![225]);
        let want = if original { vec![1, 224] } else { vec![0, 225] };
        assert_eq!(ev.envs[1].robots[0].brain_steps, want);
    }
}

fn two_rooms_path() -> Vec<Point> {
    let w = two_rooms::WAYPOINTS;
    let below_gap = (254.0, 745.0);
    let mut p = vec![below_gap, w[0], w[1], w[2], w[3], below_gap];
    p.extend_from_slice(&w[4..]);
    p
}

fn two_rooms_follower<P: Profile>() -> Evaluation {
    let mut f = [maze_follower::<P>(
        vec![two_rooms_path()],
        two_rooms::DT,
        8.0,
    )];
    run::<P, _>(&mut f, Domain::TwoRooms, true)
}

#[test]
fn two_rooms_waypoint_follower_reaches_all_fifteen_without_collision() {
    for (ev, original) in [
        (two_rooms_follower::<Corrected>(), false),
        (two_rooms_follower::<Original>(), true),
    ] {
        assert_eq!(ev.collisions, 0);
        assert_eq!(ev.envs[0].steps, 2001);
        assert_eq!(ev.fitness, 1.0);
        assert_clear(&ev.envs[0], &two_rooms::WALLS, maze_robot::RADIUS);
        // MT/SPG brain choice: the band test at the start of each step
        // (corrected), or the original's counter.
        let traj = ev.envs[0].trajectory.as_ref().unwrap();
        let mut y = two_rooms::START.1;
        let mut c = 0;
        for s in traj {
            let in_band = |y: f64| 465.0 < y && y < 716.0;
            let want = if original { c } else { u32::from(!in_band(y)) };
            assert_eq!(s.brains[0], want);
            y = s.poses[0][1];
            c = if c == 1 && in_band(y) { 0 } else { 1 };
        }
        let steps = &ev.brain_steps[0];
        assert!(steps[0] > 0 && steps[1] > 0, "both brains act: {steps:?}");
    }
}

#[test]
fn maze_robot_driving_into_walls_never_ends_closer_than_its_radius() {
    // Straight south through the hallway's bottom wall, then west through the left one.
    for target in [(255.0, 600.0), (100.0, 393.0), (250.0, 200.0)] {
        for ev in [
            run::<Corrected, _>(
                &mut [maze_follower::<Corrected>(
                    vec![vec![target], vec![]],
                    0.2,
                    1.0,
                )],
                Domain::DualTask,
                true,
            ),
            run::<Original, _>(
                &mut [maze_follower::<Original>(
                    vec![vec![target], vec![]],
                    0.2,
                    1.0,
                )],
                Domain::DualTask,
                true,
            ),
        ] {
            assert!(
                ev.envs[0].robots[0].collisions > 100,
                "it pushed against the wall"
            );
            assert_clear(&ev.envs[0], &dual_task::HALLWAY, maze_robot::RADIUS);
        }
    }
}

#[test]
fn patrol_robot_driving_at_a_wall_never_ends_closer_than_its_radius() {
    // Up the south arm and into the north arm's end wall, and diagonally into a corner.
    for path in [
        vec![(93.50375, -50.0)],
        vec![CENTRE, (60.0, 60.0)],
        vec![(110.0, 200.0)],
    ] {
        let mut f = [patrol_follower::<Corrected>(
            vec![path],
            Legs::ByEnvironment,
        )];
        let ev = run::<Corrected, _>(&mut f, Domain::LonePatrol, true);
        assert_clear(&ev.envs[0], &patrol::PLUS_MAZE, patrol::RADIUS);
    }
}

#[test]
fn hand_computed_rangefinder_and_pie_slice_at_a_known_pose() {
    // Maze robot at (380, 317), heading 0 (east), in the dual-task hallway.
    // The middle rangefinder (angle 0) hits the wall (421,166)-(419,341) at
    // x = 421 - 2 * (317 - 166) / 175.
    let robot = MazeRobot::new::<Corrected>(dual_task::DT);
    let mut body = Body::at((380.0, 317.0), 0.0);
    let mut inputs = [0.0f64; 9];
    robot.sense::<Corrected>(
        &mut body,
        &maze_robot::grid(&dual_task::HALLWAY),
        dual_task::HALLWAY_GOAL,
        &mut inputs,
    );
    let d = (421.0 - 2.0 * (317.0 - 166.0) / 175.0) - 380.0;
    assert!(
        (inputs[2] - (d - 10.5) / 40.0).abs() < 1e-12,
        "input {} vs {}",
        inputs[2],
        (d - 10.5) / 40.0
    );
    // The goal (394, 184) is up and slightly right: bearing -84 degrees, i.e. 276: the left slice.
    assert_eq!(&inputs[5..], &[0.0, 0.0, 0.0, 1.0]);
    // Patrol robot at the centre of the plus maze facing north: the two
    // middle rangefinders see 16.66 (no wall within range), so read 1.
    let robot = PatrolRobot::new::<Corrected>();
    let mut body = Body::at(CENTRE, -std::f64::consts::FRAC_PI_2);
    let mut inputs = [0.0f64; 6];
    robot.sense(&mut body, &mut inputs);
    assert_eq!(inputs[2], 1.0);
    assert_eq!(inputs[3], 1.0);
    // The leftmost ray (1.3398 rad off north, towards the west) meets the
    // line x = 78.74 at y = 93.5 - 15.16 * cos(1.3398) = 90.0, inside the
    // opening of the west arm, and never gets up to that arm's wall y = 78.74
    // within its range: no hit, so it reads 1 as well.
    let to_line = (93.50375 - 78.74) / 1.3398f64.sin();
    let y_at = 93.50375 - to_line * 1.3398f64.cos();
    assert!(y_at > 78.74 && 93.50375 - patrol::RANGE * 1.3398f64.cos() > 78.74);
    assert_eq!(inputs[0], 1.0);
}

#[test]
fn lone_patrol_robot_that_never_moves_gets_the_closed_form_score() {
    // 2425 additions of 1 - manh(H, W)/300, manh = 167.66875 (docs/spec/domains.md section 6).
    let manh = manhattan(HOME, WEST);
    assert_eq!(manh, 167.66875);
    let mut sum = 0.0f64;
    for _ in 0..2425 {
        sum += 1.0 - manh / 300.0;
    }
    assert_eq!(sum, 1069.6776041667279);
    let a = run::<Corrected, _>(&mut [Spinner::<f64>::new(6)], Domain::LonePatrol, false);
    let b = run::<Original, _>(&mut [Spinner::<f32>::new(6)], Domain::LonePatrol, false);
    assert_eq!(a.fitness.to_bits(), sum.to_bits());
    assert_eq!(b.fitness.to_bits(), sum.to_bits());
}

#[test]
fn team_patrol_robots_that_never_move_get_the_closed_form_score() {
    // Robots parked at their corrected starts: 22 samples (steps 30..660) of
    // the partial visit rewards, all divided by 10 (not allClose); the
    // return rewards are 0 because manh(r, H) = euclid(r, H) on the H.x line.
    let starts: Vec<Point> = (0..3)
        .map(|r| (93.50375, 118.11 + 30.0 * r as f64))
        .collect();
    let mut visit = [0.0f64; 3];
    for _ in 0..22 {
        for (i, p) in [WEST, NORTH, EAST].iter().enumerate() {
            let best = starts
                .iter()
                .map(|&s| (110.0 - manhattan(*p, s)) / 110.0)
                .fold(f64::NEG_INFINITY, f64::max);
            visit[i] += f64::max(0.0, best);
        }
    }
    let want = 1e-6 + visit[0] / 10.0 + 0.0 + visit[1] / 10.0 + 0.0 + visit[2] / 10.0 + 0.0;
    let mut team: Vec<_> = (0..3).map(|_| Spinner::<f64>::new(7)).collect();
    let ev = run::<Corrected, _>(&mut team, Domain::TeamPatrol, false);
    assert_eq!(
        ev.fitness.to_bits(),
        want.to_bits(),
        "{} vs {want}",
        ev.fitness
    );
    assert_eq!(team_patrol::sample_interval(), 30);
}

#[test]
fn maze_robot_that_never_moves_gets_the_closed_form_score() {
    // Outputs [1, 0, 0]: v = 0, so the robot stays at its starts.
    let hallway = 1.0 - euclid(dual_task::HALLWAY_START, dual_task::HALLWAY_GOAL) / 650.0;
    let foraging = (0.0
        + (1.0 - euclid(dual_task::FORAGING_START, dual_task::FOOD[0]) / 593.2461547851562))
        / 4.0;
    let ev = run::<Corrected, _>(&mut [Spinner::<f64>::new(9)], Domain::DualTask, false);
    assert_eq!(ev.per_env, vec![hallway, foraging]);
    assert_eq!(ev.fitness, (hallway + foraging) / 2.0);
    let tr = (0.0 + (1.0 - euclid(two_rooms::START, two_rooms::WAYPOINTS[0]) / 1209.338623046875))
        / 16.0;
    let ev = run::<Corrected, _>(&mut [Spinner::<f64>::new(9)], Domain::TwoRooms, false);
    assert_eq!(ev.fitness, tr);
    assert_eq!(ev.envs[0].steps, 2001);
}
