//! The four domains and what they share: robot bodies, the step's move and
//! collision, sensors' input scaling, and each robot's brains ("minds").
//!
//! One domain per file, each with the same shape: geometry, start state,
//! the step loop in the spec's order (sense, think, act, move, collide,
//! score), and the fitness (`docs/spec/domains.md` sections 1-3).

pub mod dual_task;
pub mod geometry;
pub mod lone_patrol;
pub mod maze_robot;
pub mod patrol;
pub mod team_patrol;
pub mod two_rooms;

use crate::brain::Brain;
use crate::math::lanes;
use crate::names::Arbitration;
use crate::profile::Scalar;
use geometry::{Point, RayFan, WallGrid, collides, wrap};

/// Rangefinder readings at or below this (after scaling) read 0, and the
/// reflex treats them as close (`docs/spec/domains.md` section 2).
pub const RANGE_CUTOFF: f64 = 0.25;

/// The scaled rangefinder input: `(d - radius) / scale`, capped at 1, then 0
/// at or below the cut-off, in the network's number type
/// (`original`: `f32(d - r) / f32(scale)` with f32 compares).
#[inline(always)]
pub fn range_input<N: Scalar>(d: f64, radius: f64, scale: f64) -> N {
    let mut s = N::from_f64(d - radius) / N::from_f64(scale);
    if s > N::ONE {
        s = N::ONE;
    }
    if s <= N::from_f64(RANGE_CUTOFF) {
        s = N::ZERO;
    }
    s
}

/// Most rangefinders of any robot (the patrol robot's six, `docs/spec/domains.md` section 2).
pub const MAX_RANGEFINDERS: usize = 6;
const _: () = assert!(
    MAX_RANGEFINDERS < lanes::SINCOS_BATCH,
    "one lane batch holds the move's angle and a ray fan"
);

/// The last sines and cosines a body computed, by the heading's bits: the
/// same heading gives the same bits, so a robot that does not turn (going
/// forward, halted) skips every transcendental of sensing and moving.
#[derive(Debug, Clone, Copy)]
struct TrigMemo {
    /// Heading bits of `move_cs`, when valid.
    move_key: Option<u64>,
    /// (cos h, sin h) of the move.
    move_cs: (f64, f64),
    /// Heading bits of `rays`, when valid.
    ray_key: Option<u64>,
    /// Per rangefinder (cos(h + a) * range, sin(h + a) * range), in lanes.
    rays: RayFan,
    /// The robot's ray angles and range, once sensing has given them (so a
    /// move can compute the next step's rays in the same lanes as its own).
    fan: Option<([f64; MAX_RANGEFINDERS], usize, f64)>,
    /// The fan's ray at angle +0, if any (the maze robot's middle ray): its
    /// angle from an unwrapped heading is the move's own.
    straight: Option<usize>,
    /// Heading bits of `aux_sc`, when valid.
    aux_key: Option<u64>,
    /// (sin, cos) of `aux(h)`.
    aux_sc: (f64, f64),
}

impl TrigMemo {
    /// Stores the rays' far-end offsets `(cos * range, sin * range)` from
    /// their `(sin, cos)`, for the heading with bits `key`.
    #[inline(always)]
    fn set_rays(&mut self, sin_cos: &[(f64, f64)], range: f64, key: u64) {
        self.rays.n = sin_cos.len();
        for (i, &(sin, cos)) in sin_cos.iter().enumerate() {
            (self.rays.dx[i], self.rays.dy[i]) = (cos * range, sin * range);
        }
        self.ray_key = Some(key);
    }
}

/// Step 1's rangefinders, shared by both robots: each ray from the body at
/// `angles` off its heading reads the nearest wall of `grid` within `range`,
/// scaled by [`range_input`] into `inputs[..angles.len()]`. With no wall in
/// reach every ray reads its range, whatever its end, so no sine or cosine
/// is computed.
#[inline(always)]
pub fn rangefinders<N: Scalar>(
    body: &mut Body,
    grid: &WallGrid,
    angles: &[f64],
    (range, radius, scale): (f64, f64, f64),
    inputs: &mut [N],
) {
    let p = body.pos();
    let walls = grid.near(p);
    if walls.is_empty() {
        inputs[..angles.len()].fill(range_input(range, radius, scale));
        return;
    }
    let n = angles.len();
    let d = geometry::ray_readings(walls, p, body.ray_offsets(angles, range), range);
    for (i, &d) in d[..n].iter().enumerate() {
        inputs[i] = range_input(d, radius, scale);
    }
}

/// A robot's body: pose, speed and collision count.
#[derive(Debug, Clone, Copy)]
pub struct Body {
    /// Position x.
    pub x: f64,
    /// Position y (grows downward).
    pub y: f64,
    /// Heading, radians, clockwise on screen.
    pub h: f64,
    /// Speed; carries over between steps until an action sets it.
    pub v: f64,
    /// Collisions so far.
    pub collisions: u32,
    memo: TrigMemo,
}

/// Bodies are equal when their poses, speeds and collisions are (the memo is a cache).
impl PartialEq for Body {
    fn eq(&self, o: &Body) -> bool {
        (self.x, self.y, self.h, self.v, self.collisions) == (o.x, o.y, o.h, o.v, o.collisions)
    }
}

impl Body {
    /// A body at rest at (x, y) with heading h.
    pub fn at(p: Point, h: f64) -> Body {
        Body {
            x: p.0,
            y: p.1,
            h,
            v: 0.0,
            collisions: 0,
            memo: TrigMemo {
                move_key: None,
                move_cs: (0.0, 0.0),
                ray_key: None,
                rays: RayFan::new(&[]),
                fan: None,
                straight: None,
                aux_key: None,
                aux_sc: (0.0, 0.0),
            },
        }
    }

    /// The position.
    #[inline(always)]
    pub fn pos(&self) -> Point {
        (self.x, self.y)
    }

    /// The offsets from the position to the rays' far ends,
    /// `(cos(h + a) * range, sin(h + a) * range)` per angle a (at most
    /// [`MAX_RANGEFINDERS`]); `angles` and `range` must be the same on every
    /// call for one body (they are the robot's constants).
    #[inline]
    pub fn ray_offsets(&mut self, angles: &[f64], range: f64) -> &RayFan {
        let key = self.h.to_bits();
        if self.memo.ray_key != Some(key) {
            if self.memo.fan.is_none() {
                let mut fan = [0.0; MAX_RANGEFINDERS];
                fan[..angles.len()].copy_from_slice(angles);
                self.memo.fan = Some((fan, angles.len(), range));
                self.memo.straight = angles.iter().position(|a| a.to_bits() == 0);
            }
            // All the rays' angles in SIMD lanes (same bits as one call each);
            // the unused lanes repeat the first angle.
            let n = angles.len();
            let mut x = [self.h + angles[0]; lanes::SINCOS_BATCH];
            for (x, &a) in x.iter_mut().zip(angles) {
                *x = self.h + a;
            }
            let mut sc = [(0.0, 0.0); lanes::SINCOS_BATCH];
            lanes::sin_cos_detected(&x, n, &mut sc);
            self.memo.set_rays(&sc[..n], range, key);
        }
        &self.memo.rays
    }

    /// `(sin h, cos h)` of the current heading h, when the last move left
    /// them (its heading needed no wrap): the bits of `math::sin_cos(h)`.
    #[inline]
    pub fn heading_sin_cos(&self) -> Option<(f64, f64)> {
        let (cos, sin) = self.memo.move_cs;
        (self.memo.move_key == Some(self.h.to_bits())).then_some((sin, cos))
    }

    /// `(sin, cos)` of `aux(h)` for the current heading h, the bits of
    /// `math::sin_cos(aux(h))`; `aux` must be the same function on every
    /// call for one body (a profile's constant).
    #[inline]
    pub fn aux_sin_cos(&mut self, aux: fn(f64) -> f64) -> (f64, f64) {
        let key = self.h.to_bits();
        if self.memo.aux_key != Some(key) {
            let x = [aux(self.h); lanes::SINCOS_BATCH];
            let mut sc = [(0.0, 0.0); 1];
            lanes::sin_cos_detected(&x, 1, &mut sc);
            self.memo.aux_sc = sc[0];
            self.memo.aux_key = Some(key);
        }
        self.memo.aux_sc
    }

    /// The move's (cos h, sin h) for the current heading; when the robot's
    /// ray fan is known, the next step's rays (from the wrapped heading) are
    /// computed in the same lanes, so sensing finds them in the memo.
    #[inline]
    fn move_cos_sin(&mut self) -> (f64, f64) {
        let key = self.h.to_bits();
        if self.memo.move_key != Some(key) {
            let mut x = [self.h; lanes::SINCOS_BATCH];
            let mut n = 0;
            let next = wrap(self.h);
            let fan = self
                .memo
                .fan
                .filter(|_| self.memo.ray_key != Some(next.to_bits()));
            if let Some((angles, k, _)) = fan {
                for (x, &a) in x.iter_mut().zip(&angles[..k]) {
                    *x = next + a;
                }
                n = k;
            }
            // The move's angle is the next step's straight ray's when the
            // heading needs no wrap (the maze robot's middle ray, at +0):
            // the same argument, so the same bits, in one lane fewer.
            let m = match self
                .memo
                .straight
                .filter(|&i| i < n && x[i].to_bits() == key)
            {
                Some(i) => i,
                None => {
                    x[n] = self.h;
                    n += 1;
                    n - 1
                }
            };
            let mut sc = [(0.0, 0.0); lanes::SINCOS_BATCH];
            lanes::sin_cos_detected(&x, n, &mut sc);
            let (sin, cos) = sc[m];
            self.memo.move_cs = (cos, sin);
            self.memo.move_key = Some(key);
            if let Some((_, k, range)) = fan {
                self.memo.set_rays(&sc[..k], range, next.to_bits());
            }
        }
        self.memo.move_cs
    }

    /// Steps 4 and 5 of section 1: move with this step's v and turned h
    /// (`dt_move` = the profile's dt), wrap h, and undo the move on
    /// contact with a wall. Returns whether it collided.
    // Not inlined, so `scripts/callgrind.sh` can count it apart.
    #[inline(never)]
    pub fn advance(&mut self, dt_move: f64, walls: &WallGrid, radius: f64) -> bool {
        let (ox, oy) = (self.x, self.y);
        let (c, s) = self.move_cos_sin();
        self.x += (c * self.v) * dt_move;
        self.y += (s * self.v) * dt_move;
        self.h = wrap(self.h);
        if collides(walls.near_disc(self.pos()), self.pos(), radius) {
            self.x = ox;
            self.y = oy;
            self.collisions += 1;
            true
        } else {
            false
        }
    }
}

/// What drives one robot: fills nothing itself, but owns the substrate
/// input buffer the domain writes, decides the acting brain (step 2), and
/// exposes each brain's outputs [left, forward, right, preference]. A
/// [`Mind`] does this with decoded brains; `crate::scripted` has
/// non-neural controllers that act through the same effectors.
pub trait Agent<N: Scalar> {
    /// Clears all state (start of an environment).
    fn reset(&mut self);
    /// The substrate inputs the domain fills in step 1.
    fn inputs_mut(&mut self) -> &mut [N];
    /// The inputs of this step.
    fn inputs(&self) -> &[N];
    /// Step 2: activate and return the acting brain; `task_brain` is the
    /// task division's choice, `body` the robot's state at the start of the step.
    fn think(&mut self, task_brain: usize, body: &Body) -> usize;
    /// Output k (left, forward, right, preference) of brain m after `think`.
    fn value(&self, m: usize, k: usize) -> N;
    /// The action outputs [left, forward, right] of brain m.
    #[inline(always)]
    fn actions(&self, m: usize) -> [N; 3] {
        [self.value(m, 0), self.value(m, 1), self.value(m, 2)]
    }
    /// Steps each brain acted since the last reset.
    fn brain_steps(&self) -> &[u64];
}

/// One robot's brains, input buffer and brain-use counters.
#[derive(Debug, Clone)]
pub struct Mind<N> {
    /// The robot's own brains (own state).
    pub brains: Vec<Brain<N>>,
    /// The substrate inputs of this step.
    pub inputs: Vec<N>,
    /// Steps each brain acted in the current environment.
    pub brain_steps: Vec<u64>,
    arbitration: Arbitration,
}

impl<N: Scalar> Mind<N> {
    /// A mind over `brains` with `inputs` substrate inputs.
    pub fn new(brains: Vec<Brain<N>>, inputs: usize, arbitration: Arbitration) -> Mind<N> {
        let n = brains.len();
        Mind {
            brains,
            inputs: vec![N::ZERO; inputs],
            brain_steps: vec![0; n],
            arbitration,
        }
    }
}

impl<N: Scalar> Agent<N> for Mind<N> {
    fn reset(&mut self) {
        self.brains.iter_mut().for_each(Brain::reset);
        self.brain_steps.fill(0);
    }

    #[inline(always)]
    fn inputs_mut(&mut self) -> &mut [N] {
        &mut self.inputs
    }

    #[inline(always)]
    fn inputs(&self) -> &[N] {
        &self.inputs
    }

    #[inline(always)]
    fn value(&self, m: usize, k: usize) -> N {
        self.brains[m].value(k)
    }

    fn brain_steps(&self) -> &[u64] {
        &self.brain_steps
    }

    /// Step 2: activates the brain(s) on this step's inputs and returns the
    /// acting brain: the only one (1M), the task division's (MT, SPG; only
    /// it is activated), or the highest preference, ties to the lowest
    /// index, after activating every brain (2M, 3M, MM).
    #[inline]
    fn think(&mut self, task_brain: usize, _body: &Body) -> usize {
        let acting = match self.arbitration {
            Arbitration::Single => {
                self.brains[0].activate(&self.inputs);
                0
            }
            Arbitration::TaskDivision => {
                self.brains[task_brain].activate(&self.inputs);
                task_brain
            }
            Arbitration::Preference => {
                for b in self.brains.iter_mut() {
                    b.activate(&self.inputs);
                }
                let mut best = 0;
                for i in 1..self.brains.len() {
                    if self.brains[i].preference() > self.brains[best].preference() {
                        best = i;
                    }
                }
                best
            }
        };
        self.brain_steps[acting] += 1;
        acting
    }
}

/// What one robot did in one environment.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RobotOutcome {
    /// Steps each brain acted.
    pub brain_steps: Vec<u64>,
    /// Collisions.
    pub collisions: u64,
    /// Final [x, y, heading].
    pub final_pose: [f64; 3],
}

/// One recorded step: every robot's pose after the step and the brain that acted.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrajectoryStep {
    /// Per robot [x, y, heading] after the step.
    pub poses: Vec<[f64; 3]>,
    /// Per robot, the acting brain.
    pub brains: Vec<u32>,
}

/// One environment's outcome.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnvOutcome {
    /// The environment's score (before the evaluation's 1e-7 floor).
    pub score: f64,
    /// Steps run.
    pub steps: u32,
    /// Per robot.
    pub robots: Vec<RobotOutcome>,
    /// Per-step poses and acting brains, when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<Vec<TrajectoryStep>>,
}

/// Per-step recording of one environment (a no-op unless enabled).
#[derive(Debug, Default)]
pub struct Recorder {
    steps: Option<Vec<TrajectoryStep>>,
}

impl Recorder {
    /// A recorder that keeps the trajectory when `on`.
    pub fn new(on: bool) -> Recorder {
        Recorder {
            steps: on.then(Vec::new),
        }
    }

    /// Records a step, if enabled.
    #[inline]
    pub fn record(&mut self, bodies: &[Body], brains: &[usize]) {
        if let Some(steps) = &mut self.steps {
            steps.push(TrajectoryStep {
                poses: bodies.iter().map(|b| [b.x, b.y, b.h]).collect(),
                brains: brains.iter().map(|&b| b as u32).collect(),
            });
        }
    }

    /// Finishes the environment's outcome.
    pub fn finish<N: Scalar, A: Agent<N>>(
        self,
        score: f64,
        steps: u32,
        bodies: &[Body],
        agents: &[A],
    ) -> EnvOutcome {
        EnvOutcome {
            score,
            steps,
            robots: bodies
                .iter()
                .zip(agents)
                .map(|(b, m)| RobotOutcome {
                    brain_steps: m.brain_steps().to_vec(),
                    collisions: b.collisions as u64,
                    final_pose: [b.x, b.y, b.h],
                })
                .collect(),
            trajectory: self.steps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math;
    use crate::profile::{Corrected, Original, Profile};
    use crate::rng::RunRng;

    /// The memo gives, step after step, the bits a body without one would
    /// compute: every ray end, the move, and `original`'s pie-slice sine and
    /// cosine (which the move computes a step ahead in its lanes), over walks
    /// that turn, go straight (memo hits), and cross the wrap at +-pi.
    #[test]
    fn the_trig_memo_gives_the_scalar_bits_along_a_walk() {
        let grid = WallGrid::new(&[], 50.5, 10.5, 16.0);
        let angles = [-1.3398, -0.6699, 0.0, 0.6699, 1.3398];
        let mut rng = RunRng::new(3);
        let mut slices = [0usize; 5];
        for walk in 0..200 {
            let h0 = (rng.uniform() - 0.5) * 7.0;
            let mut body = Body::at((300.0 * rng.uniform(), 300.0 * rng.uniform()), h0);
            let mut plain = body;
            body.v = 5.0;
            plain.v = 5.0;
            let goal = (
                (400.0 * rng.uniform()).trunc(),
                (400.0 * rng.uniform()).trunc(),
            );
            for step in 0..60 {
                // Sensing as the maze robot does it: rays, then the pie slice.
                let fan = *body.ray_offsets(&angles, 50.5);
                for (i, &a) in angles.iter().enumerate() {
                    let (s, c) = math::sin_cos(plain.h + a);
                    assert_eq!(
                        fan.dx[i].to_bits(),
                        (c * 50.5).to_bits(),
                        "walk {walk} step {step}"
                    );
                    assert_eq!(
                        fan.dy[i].to_bits(),
                        (s * 50.5).to_bits(),
                        "walk {walk} step {step}"
                    );
                }
                let slice = Original::pie_slice_of(goal, &mut body);
                assert_eq!(slice, Original::pie_slice(goal, plain.pos(), plain.h));
                assert_eq!(
                    Corrected::pie_slice_of(goal, &mut body),
                    Corrected::pie_slice(goal, plain.pos(), plain.h)
                );
                slices[slice] += 1;
                // Turn by a random amount, not at all, or past +-pi.
                let dh = match (walk + step) % 4 {
                    0 => 0.0,
                    1 => 3.5 * (rng.uniform() - 0.5),
                    2 => 6.5,
                    _ => 0.3 * rng.uniform(),
                };
                body.h += dh;
                plain.h += dh;
                body.advance(0.2, &grid, 10.5);
                let (s, c) = math::sin_cos(plain.h);
                plain.x += (c * plain.v) * 0.2;
                plain.y += (s * plain.v) * 0.2;
                plain.h = wrap(plain.h);
                assert_eq!(body, plain, "walk {walk} step {step}");
            }
        }
        assert!(
            slices[..4].iter().all(|&n| n > 1000),
            "every slice seen: {slices:?}"
        );
    }
}
