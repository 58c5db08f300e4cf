//! Scripted (non-neural) controllers that act through the robots' own effectors.
//!
//! `docs/spec/domains.md` section 6: a waypoint follower steers a patrol robot
//! through one-hot outputs [left, forward, right] into the discrete action
//! (reflex included) and a maze robot through outputs in [0, 1] into the
//! continuous control. They read the true pose, not the sensors, so they
//! check the simulation's geometry, effectors and scoring independently of
//! any network. Used by the domain tests and as reference behaviour.

use crate::domain::geometry::{Point, euclid, wrap};
use crate::domain::{Agent, Body};
use crate::math;
use crate::profile::Scalar;

/// How the follower's outputs drive the robot.
#[derive(Debug, Clone, Copy)]
pub enum Drive {
    /// Patrol robot: one-hot outputs; forward when the heading error is within `tau`.
    Patrol {
        /// The robot's turn per step.
        tau: f64,
    },
    /// Maze robot: proportional turn, `max_turn` radians per step at full output.
    Maze {
        /// `TURN_GAIN * dt`.
        max_turn: f64,
    },
}

/// Which path a follower follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Legs {
    /// Path i in environment i (the dual task's hallway, then foraging).
    ByEnvironment,
    /// Path i while the task division says i (team patrol: before and after the signal).
    ByTask,
}

/// Steers towards each point of a path in turn; at the end of a path it
/// stops (patrol: turns in place, which sets v = 0; maze: zero speed).
#[derive(Debug, Clone)]
pub struct Follower<N> {
    paths: Vec<Vec<Point>>,
    legs: Legs,
    drive: Drive,
    tolerance: f64,
    inputs: Vec<N>,
    out: [N; 3],
    env: usize,
    leg: usize,
    next: usize,
    steps: Vec<u64>,
}

impl<N: Scalar> Follower<N> {
    /// A follower with `inputs` substrate inputs (filled by the domain, unread).
    pub fn new(
        paths: Vec<Vec<Point>>,
        legs: Legs,
        drive: Drive,
        tolerance: f64,
        inputs: usize,
    ) -> Self {
        Follower {
            paths,
            legs,
            drive,
            tolerance,
            inputs: vec![N::ZERO; inputs],
            out: [N::ZERO; 3],
            env: usize::MAX,
            leg: 0,
            next: 0,
            steps: vec![0],
        }
    }

    fn outputs(&self, body: &Body) -> [f64; 3] {
        let path = &self.paths[self.leg.min(self.paths.len() - 1)];
        let Some(&target) = path.get(self.next) else {
            return match self.drive {
                Drive::Patrol { .. } => [1.0, 0.0, 0.0],
                Drive::Maze { .. } => [0.0, 0.0, 0.0],
            };
        };
        let err = wrap(math::atan2(target.1 - body.y, target.0 - body.x) - body.h);
        match self.drive {
            Drive::Patrol { tau } => {
                if err.abs() <= tau {
                    [0.0, 1.0, 0.0]
                } else if err > 0.0 {
                    [0.0, 0.0, 1.0]
                } else {
                    [1.0, 0.0, 0.0]
                }
            }
            Drive::Maze { max_turn } => {
                let turn = (err / max_turn).clamp(-1.0, 1.0);
                let speed = if err.abs() < 0.6 { 1.0 } else { 0.3 };
                [f64::max(0.0, -turn), speed, f64::max(0.0, turn)]
            }
        }
    }
}

impl<N: Scalar> Agent<N> for Follower<N> {
    fn reset(&mut self) {
        self.env = self.env.wrapping_add(1);
        self.next = 0;
        self.leg = if self.legs == Legs::ByEnvironment {
            self.env
        } else {
            0
        };
        self.steps.fill(0);
    }

    fn inputs_mut(&mut self) -> &mut [N] {
        &mut self.inputs
    }

    fn inputs(&self) -> &[N] {
        &self.inputs
    }

    fn think(&mut self, task_brain: usize, body: &Body) -> usize {
        if self.legs == Legs::ByTask && task_brain != self.leg {
            self.leg = task_brain;
            self.next = 0;
        }
        let path = &self.paths[self.leg.min(self.paths.len() - 1)];
        while self.next < path.len() && euclid(body.pos(), path[self.next]) < self.tolerance {
            self.next += 1;
        }
        self.out = self.outputs(body).map(N::from_f64);
        // It acts "with" the task division's brain, so the counters and the
        // trajectory show the switches an MT genome would make.
        if self.steps.len() <= task_brain {
            self.steps.resize(task_brain + 1, 0);
        }
        self.steps[task_brain] += 1;
        task_brain
    }

    fn value(&self, _m: usize, k: usize) -> N {
        if k < 3 { self.out[k] } else { N::ZERO }
    }

    fn brain_steps(&self) -> &[u64] {
        &self.steps
    }
}

/// Always chooses "turn left" (patrol: v = 0, so the robot never moves).
#[derive(Debug, Clone)]
pub struct Spinner<N> {
    inputs: Vec<N>,
    steps: Vec<u64>,
}

impl<N: Scalar> Spinner<N> {
    /// A spinner with `inputs` substrate inputs.
    pub fn new(inputs: usize) -> Self {
        Spinner {
            inputs: vec![N::ZERO; inputs],
            steps: vec![0],
        }
    }
}

impl<N: Scalar> Agent<N> for Spinner<N> {
    fn reset(&mut self) {
        self.steps.fill(0);
    }
    fn inputs_mut(&mut self) -> &mut [N] {
        &mut self.inputs
    }
    fn inputs(&self) -> &[N] {
        &self.inputs
    }
    fn think(&mut self, _task_brain: usize, _body: &Body) -> usize {
        self.steps[0] += 1;
        0
    }
    fn value(&self, _m: usize, k: usize) -> N {
        if k == 0 { N::ONE } else { N::ZERO }
    }
    fn brain_steps(&self) -> &[u64] {
        &self.steps
    }
}
