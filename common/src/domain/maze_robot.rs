//! The maze robot of the dual task and two rooms: rangefinders, pie slices, continuous control.
//!
//! `docs/spec/domains.md` section 3: a disc of radius 10.5 with five
//! rangefinders, four binary pie slices towards a goal, and continuous
//! speed and turn outputs (no reflex).

use super::geometry::{Point, WallGrid};
use super::{Body, rangefinders};
use crate::profile::{Profile, Scalar};

/// Robot radius (section 3).
pub const RADIUS: f64 = 10.5;
/// Rangefinder input scale: `(d - 10.5) / 40` (section 3).
pub const RANGE_SCALE: f64 = 40.0;
/// Rangefinder range, 40 + 10.5 = 50.5 (section 3).
pub const RANGE: f64 = RANGE_SCALE + RADIUS;
/// The outermost rangefinders' angle either side of the heading (section 3).
pub const RANGE_SPREAD: f64 = 1.3398;
/// Speed at output 1: `v = 20 * o1` (section 3).
pub const MAX_SPEED: f64 = 20.0;
/// Turn gain: `h += ((o2 - o0) * 4.28) * dt` (section 3).
pub const TURN_GAIN: f64 = 4.28;
/// Initial heading (section 3).
pub const INITIAL_HEADING: f64 = 0.0;
/// Rangefinders of the maze robot.
pub const RANGEFINDERS: usize = 5;
/// Pie slices (front, right, back, left).
pub const PIE_SLICES: usize = 4;
/// Substrate inputs: rangefinders then pie slices.
pub const INPUTS: usize = RANGEFINDERS + PIE_SLICES;

/// Side of the maze domains' culling cells (a tuning choice, not the spec's).
pub const GRID_CELL: f64 = 16.0;

/// The culling grid of a maze robot's walls.
pub fn grid(walls: &[super::geometry::Wall]) -> WallGrid {
    WallGrid::new(walls, RANGE, RADIUS, GRID_CELL)
}

/// The maze robot's constants under a profile and time step.
#[derive(Debug, Clone)]
pub struct MazeRobot {
    /// Rangefinder angles relative to the heading, leftmost first.
    pub angles: [f64; RANGEFINDERS],
    /// The domain's dt (control).
    pub dt: f64,
    /// dt of the position update.
    pub dt_move: f64,
}

impl MazeRobot {
    /// The constants under profile P for time step dt.
    pub fn new<P: Profile>(dt: f64) -> MazeRobot {
        let a = P::rangefinder_angles(RANGEFINDERS, -RANGE_SPREAD, RANGE_SPREAD);
        MazeRobot {
            angles: a.try_into().expect("five angles"),
            dt,
            dt_move: P::move_dt(dt),
        }
    }

    /// Step 1: five rangefinder inputs, then the four pie slices towards `goal`.
    // Not inlined, so `scripts/callgrind.sh` can count sensing apart.
    #[inline(never)]
    pub fn sense<P: Profile>(
        &self,
        body: &mut Body,
        grid: &WallGrid,
        goal: Point,
        inputs: &mut [P::Net],
    ) {
        rangefinders(
            body,
            grid,
            &self.angles,
            (RANGE, RADIUS, RANGE_SCALE),
            inputs,
        );
        let on = P::pie_slice_of(goal, body);
        for k in 0..PIE_SLICES {
            inputs[RANGEFINDERS + k] = if k == on { P::Net::ONE } else { P::Net::ZERO };
        }
    }

    /// Step 3: continuous control from outputs [o0, o1, o2].
    #[inline]
    pub fn act<P: Profile>(&self, body: &mut Body, outputs: [P::Net; 3]) {
        let (v, dh) = P::maze_control(outputs, MAX_SPEED, TURN_GAIN, self.dt);
        body.v = v;
        body.h += dh;
    }
}
