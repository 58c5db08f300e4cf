//! What a viewer needs to draw a domain's environments: walls, waypoints,
//! starts, robot radius and rangefinders, taken from the domain files so
//! that a replay shows exactly the geometry that was simulated.

use serde::Serialize;

use crate::domain::geometry::{Point, Wall};
use crate::domain::{dual_task, maze_robot, patrol, team_patrol, two_rooms};
use crate::names::{Domain, ProfileKind};
use crate::profile::{Corrected, Original, Profile};

/// A labelled point of an environment (goal, food, waypoint, patrol target).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mark {
    /// What it is.
    pub label: String,
    /// Where.
    pub at: Point,
    /// How close counts as reaching it.
    pub radius: f64,
}

/// One environment of a domain.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnvScene {
    /// Its name.
    pub name: &'static str,
    /// Walls as [ax, ay, bx, by].
    pub walls: Vec<[f64; 4]>,
    /// Goals and waypoints.
    pub marks: Vec<Mark>,
    /// Robot radius.
    pub robot_radius: f64,
    /// Rangefinder angles relative to the heading.
    pub ray_angles: Vec<f64>,
    /// Rangefinder reach from the robot's centre.
    pub ray_range: f64,
}

fn walls(w: &[Wall]) -> Vec<[f64; 4]> {
    w.iter().map(|w| [w.a.0, w.a.1, w.b.0, w.b.1]).collect()
}

fn marks(label: &str, points: &[Point], radius: f64) -> Vec<Mark> {
    points
        .iter()
        .enumerate()
        .map(|(i, &at)| Mark {
            label: format!("{label} {}", i + 1),
            at,
            radius,
        })
        .collect()
}

/// The environments of a domain, in the order the evaluation runs them.
pub fn scene(domain: Domain, profile: ProfileKind) -> Vec<EnvScene> {
    match profile {
        ProfileKind::Corrected => scene_of::<Corrected>(domain),
        ProfileKind::Original => scene_of::<Original>(domain),
    }
}

fn scene_of<P: Profile>(domain: Domain) -> Vec<EnvScene> {
    let patrol_rays = P::rangefinder_angles(
        patrol::RANGEFINDERS,
        -patrol::RANGE_SPREAD,
        patrol::RANGE_SPREAD,
    );
    let maze_rays = P::rangefinder_angles(
        maze_robot::RANGEFINDERS,
        -maze_robot::RANGE_SPREAD,
        maze_robot::RANGE_SPREAD,
    );
    let patrol_env = |name, targets: &[Point], reach: f64| EnvScene {
        name,
        walls: walls(&patrol::PLUS_MAZE),
        marks: {
            let mut m = marks("target", targets, reach);
            m.push(Mark {
                label: "home".into(),
                at: patrol::HOME,
                radius: reach,
            });
            m
        },
        robot_radius: patrol::RADIUS,
        ray_angles: patrol_rays.clone(),
        ray_range: patrol::RANGE,
    };
    match domain {
        Domain::TeamPatrol => vec![patrol_env(
            "plus maze",
            &team_patrol::TARGETS,
            team_patrol::VISIT_DISTANCE,
        )],
        Domain::LonePatrol => vec![patrol_env(
            "plus maze",
            &[patrol::WEST, patrol::EAST, patrol::NORTH],
            crate::domain::lone_patrol::REACH_DISTANCE,
        )],
        Domain::DualTask => vec![
            EnvScene {
                name: "hallway",
                walls: walls(&dual_task::HALLWAY),
                marks: vec![Mark {
                    label: "goal".into(),
                    at: dual_task::HALLWAY_GOAL,
                    radius: dual_task::GOAL_DISTANCE,
                }],
                robot_radius: maze_robot::RADIUS,
                ray_angles: maze_rays.clone(),
                ray_range: maze_robot::RANGE,
            },
            EnvScene {
                name: "foraging",
                walls: Vec::new(),
                marks: marks("food", &dual_task::FOOD, dual_task::FOOD_DISTANCE),
                robot_radius: maze_robot::RADIUS,
                ray_angles: maze_rays,
                ray_range: maze_robot::RANGE,
            },
        ],
        Domain::TwoRooms => vec![EnvScene {
            name: "two rooms",
            walls: walls(&two_rooms::WALLS),
            marks: marks(
                "waypoint",
                &two_rooms::WAYPOINTS,
                two_rooms::WAYPOINT_DISTANCE,
            ),
            robot_radius: maze_robot::RADIUS,
            ray_angles: maze_rays,
            ray_range: maze_robot::RANGE,
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_domain_has_its_environments_and_rays() {
        for &d in Domain::ALL {
            let s = scene(d, ProfileKind::Original);
            let envs = if d == Domain::DualTask { 2 } else { 1 };
            assert_eq!(s.len(), envs, "{d}");
            let rays = match d {
                Domain::TeamPatrol | Domain::LonePatrol => patrol::RANGEFINDERS,
                _ => maze_robot::RANGEFINDERS,
            };
            assert!(
                s.iter()
                    .all(|e| e.ray_angles.len() == rays && !e.marks.is_empty())
            );
        }
        assert_eq!(
            scene(Domain::TwoRooms, ProfileKind::Corrected)[0]
                .walls
                .len(),
            26
        );
    }
}
