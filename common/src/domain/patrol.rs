//! The patrol robot and the plus maze, shared by team and lone patrol.
//!
//! `docs/spec/domains.md` section 2: a disc of radius 6.5 with six
//! rangefinders, driven by a discrete choice of left, forward or right
//! with a wall-avoiding reflex on forward.

use super::geometry::{Point, Wall, WallGrid};
use super::{Body, rangefinders};
use crate::profile::{PatrolChoice, Profile, Scalar};

/// Robot radius (section 2).
pub const RADIUS: f64 = 6.5;
/// Forward speed (section 2).
pub const SPEED: f64 = 9.0;
/// Turn rate omega = 6.28 / 3 rad/s, numerator (section 2): the original's 2 * 3.14, not tau.
#[allow(clippy::approx_constant)]
pub const OMEGA_NUM: f64 = 6.28;
/// Turn rate omega = 6.28 / 3 rad/s, denominator (section 2).
pub const OMEGA_DEN: f64 = 3.0;
/// Time step (section 2).
pub const DT: f64 = 0.033;
/// The outermost rangefinders' angle either side of the heading (section 2).
pub const RANGE_SPREAD: f64 = 1.3398;
/// Rangefinder input scale: `s = (d - 6.5) / 10.16` (section 2).
pub const RANGE_SCALE: f64 = 10.16;
/// Rangefinder range, the f64 sum 10.16 + 6.5 = 16.66 (section 2).
pub const RANGE: f64 = RANGE_SCALE + RADIUS;
/// Initial heading in degrees, converted with the profile's pi (section 2).
pub const INITIAL_HEADING_DEGREES: f64 = 270.0;

/// West target W (section 2, plus maze).
pub const WEST: Point = (10.0, 93.0);
/// North target N.
pub const NORTH: Point = (93.0, 10.0);
/// East target E.
pub const EAST: Point = (177.0, 93.0);
/// Home H.
pub const HOME: Point = (93.50375, 177.165);

/// The plus maze: centre square [78.74, 108.2675]^2, four arms to 0 and 187.0075 (section 2).
pub const PLUS_MAZE: [Wall; 12] = [
    Wall::new(0.0, 78.74, 78.74, 78.74),
    Wall::new(78.74, 0.0, 78.74, 78.74),
    Wall::new(78.74, 0.0, 108.2675, 0.0),
    Wall::new(108.2675, 78.74, 108.2675, 0.0),
    Wall::new(108.2675, 78.74, 187.0075, 78.74),
    Wall::new(187.0075, 108.2675, 187.0075, 78.74),
    Wall::new(187.0075, 108.2675, 108.2675, 108.2675),
    Wall::new(108.2675, 187.0075, 108.2675, 108.2675),
    Wall::new(108.2675, 187.0075, 78.74, 187.0075),
    Wall::new(78.74, 108.2675, 78.74, 187.0075),
    Wall::new(78.74, 108.2675, 0.0, 108.2675),
    Wall::new(0.0, 78.74, 0.0, 108.2675),
];

/// Side of the plus maze's culling cells (a tuning choice, not the spec's).
const GRID_CELL: f64 = 8.0;

/// The plus maze's walls, culled per cell for the rangefinders and the body.
pub fn plus_maze() -> &'static WallGrid {
    static GRID: std::sync::OnceLock<WallGrid> = std::sync::OnceLock::new();
    GRID.get_or_init(|| WallGrid::new(&PLUS_MAZE, RANGE, RADIUS, GRID_CELL))
}

/// Rangefinders of the patrol robot.
pub const RANGEFINDERS: usize = 6;

/// The patrol robot's constants under profile P.
#[derive(Debug, Clone)]
pub struct PatrolRobot {
    /// Rangefinder angles relative to the heading, leftmost first.
    pub angles: [f64; RANGEFINDERS],
    /// Turn increment tau per step.
    pub tau: f64,
    /// dt of the position update.
    pub dt_move: f64,
    /// Initial heading.
    pub heading: f64,
}

impl PatrolRobot {
    /// The constants under profile P.
    pub fn new<P: Profile>() -> PatrolRobot {
        let a = P::rangefinder_angles(RANGEFINDERS, -RANGE_SPREAD, RANGE_SPREAD);
        PatrolRobot {
            angles: a.try_into().expect("six angles"),
            tau: P::patrol_tau(DT, OMEGA_NUM, OMEGA_DEN),
            dt_move: P::move_dt(DT),
            heading: (INITIAL_HEADING_DEGREES / 180.0) * P::HEADING_PI,
        }
    }

    /// Step 1: the six scaled rangefinder inputs, written to `inputs[..6]`.
    // Not inlined, so `scripts/callgrind.sh` can count sensing apart.
    #[inline(never)]
    pub fn sense<N: Scalar>(&self, body: &mut Body, inputs: &mut [N]) {
        rangefinders(
            body,
            plus_maze(),
            &self.angles,
            (RANGE, RADIUS, RANGE_SCALE),
            inputs,
        );
    }

    /// Step 3: the discrete action from outputs [left, forward, right], with
    /// the reflex on the rangefinder inputs when forward is chosen.
    #[inline]
    pub fn act<P: Profile>(&self, body: &mut Body, outputs: [P::Net; 3], s: &[P::Net]) {
        let close = |v: P::Net| v <= P::Net::from_f64(super::RANGE_CUTOFF);
        match P::patrol_choice(outputs) {
            PatrolChoice::Forward => {
                if close(s[0]) || close(s[1]) {
                    body.h += self.tau;
                } else if close(s[2]) || close(s[3]) {
                    body.v = 0.0;
                } else if close(s[4]) || close(s[5]) {
                    body.h -= self.tau;
                } else {
                    body.v = SPEED;
                }
            }
            PatrolChoice::Left => {
                body.v = 0.0;
                body.h -= self.tau;
            }
            PatrolChoice::Right => {
                body.v = 0.0;
                body.h += self.tau;
            }
            PatrolChoice::Halt => body.v = 0.0,
        }
    }
}
