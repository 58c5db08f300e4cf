//! World geometry with the exact formulas of `docs/spec/domains.md` section 1.
//!
//! The rangefinder and collision tests are written out by hand, in the
//! spec's operation order, because that order fixes the rounding and the
//! goldens depend on it; parry2d-f64 computes the same quantities with other
//! operation orders (and so other last bits), so it serves as the
//! independent check in this module's tests rather than in the hot loop.
//! [`ray_readings`] runs a robot's rays in SIMD lanes with the same
//! operations per lane.

use crate::math::lanes::{Path, SINCOS_BATCH};
use crate::math::simd::Simd;
#[cfg(target_arch = "x86_64")]
use crate::math::simd::{Avx2, Avx512};

/// A 2-D point (f64 in both profiles).
pub type Point = (f64, f64);

/// A wall segment A-B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// One end.
    pub a: Point,
    /// The other end.
    pub b: Point,
}

impl Wall {
    /// The wall from (ax, ay) to (bx, by).
    pub const fn new(ax: f64, ay: f64, bx: f64, by: f64) -> Wall {
        Wall {
            a: (ax, ay),
            b: (bx, by),
        }
    }
}

/// Euclidean distance `sqrt(dx*dx + dy*dy)`.
#[inline(always)]
pub fn euclid(p: Point, q: Point) -> f64 {
    let (dx, dy) = (p.0 - q.0, p.1 - q.1);
    (dx * dx + dy * dy).sqrt()
}

/// Manhattan distance `|dx| + |dy|`.
#[inline(always)]
pub fn manhattan(p: Point, q: Point) -> f64 {
    (p.0 - q.0).abs() + (p.1 - q.1).abs()
}

/// Wraps a heading into [-pi, pi] with the f64 pi (section 1).
#[inline(always)]
pub fn wrap(mut h: f64) -> f64 {
    use std::f64::consts::PI;
    while h > PI {
        h -= PI * 2.0;
    }
    while h < -PI {
        h += PI * 2.0;
    }
    h
}

/// The reading of a ray from `p` to `q` (the ray's far end at the range):
/// the smallest hit distance below `range`, else `range` (section 1).
#[inline]
pub fn ray_reading(walls: &[Wall], p: Point, q: Point, range: f64) -> f64 {
    let (c, d) = (p, q);
    let (dcx, dcy) = (d.0 - c.0, d.1 - c.1);
    let mut reading = range;
    for w in walls {
        let (a, b) = (w.a, w.b);
        let bot = (b.0 - a.0) * dcy - (b.1 - a.1) * dcx;
        if bot == 0.0 {
            continue;
        }
        // Early out: s is computed only when r is in range (the same values
        // as computing both, in the same operation order).
        let r = ((a.1 - c.1) * dcx - (a.0 - c.0) * dcy) / bot;
        if !(r > 0.0 && r < 1.0) {
            continue;
        }
        let s = ((a.1 - c.1) * (b.0 - a.0) - (a.0 - c.0) * (b.1 - a.1)) / bot;
        if s > 0.0 && s < 1.0 {
            let hit = (a.0 + r * (b.0 - a.0), a.1 + r * (b.1 - a.1));
            let dist = euclid(p, hit);
            if dist < reading {
                reading = dist;
            }
        }
    }
    reading
}

/// Up to [`SINCOS_BATCH`] rays as offsets from their origin to their far
/// ends, in lanes: ray i ends at `p + (dx[i], dy[i])`; lanes past `n` are
/// padding (any finite value).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayFan {
    /// x offsets of the far ends.
    pub dx: [f64; SINCOS_BATCH],
    /// y offsets of the far ends.
    pub dy: [f64; SINCOS_BATCH],
    /// Rays in use.
    pub n: usize,
}

impl RayFan {
    /// A fan of `offsets` (at most [`SINCOS_BATCH`]).
    pub fn new(offsets: &[(f64, f64)]) -> RayFan {
        let mut fan = RayFan {
            dx: [0.0; SINCOS_BATCH],
            dy: [0.0; SINCOS_BATCH],
            n: offsets.len(),
        };
        for (i, &(dx, dy)) in offsets.iter().enumerate() {
            fan.dx[i] = dx;
            fan.dy[i] = dy;
        }
        fan
    }
}

/// [`ray_reading`] of every ray of `fan` from `p` at once, ray i in lane i:
/// each lane does [`ray_reading`]'s operations in its order (no fused
/// multiply-add), so the bits are the same; the `r` early-out becomes a
/// mask, which selects the same walls. Lanes past `fan.n` are unspecified.
#[inline]
pub fn ray_readings(walls: &[Wall], p: Point, fan: &RayFan, range: f64) -> [f64; SINCOS_BATCH] {
    match Path::detect_arithmetic() {
        // SAFETY: the detected path's features are present.
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => unsafe { ray_readings_avx512(walls, p, fan, range) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => unsafe { ray_readings_avx2(walls, p, fan, range) },
        _ => ray_readings_on(Path::Portable, walls, p, fan, range),
    }
}

/// [`ray_readings`] on a given path (the tests run every path the CPU has).
///
/// # Panics
/// If the CPU lacks the path.
pub fn ray_readings_on(
    path: Path,
    walls: &[Wall],
    p: Point,
    fan: &RayFan,
    range: f64,
) -> [f64; SINCOS_BATCH] {
    match path {
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => {
            assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: AVX-512F checked (FMA is implied by the path).
            unsafe { ray_readings_avx512(walls, p, fan, range) }
        }
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => {
            assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: AVX2 checked (FMA is implied by the path).
            unsafe { ray_readings_avx2(walls, p, fan, range) }
        }
        _ => std::array::from_fn(|i| {
            ray_reading(walls, p, (p.0 + fan.dx[i], p.1 + fan.dy[i]), range)
        }),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
unsafe fn ray_readings_avx512(walls: &[Wall], p: Point, fan: &RayFan, range: f64) -> [f64; 8] {
    let mut r = [0.0; 8];
    ray_readings_v::<Avx512>(walls, p, &fan.dx, &fan.dy, range).store(&mut r);
    r
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn ray_readings_avx2(walls: &[Wall], p: Point, fan: &RayFan, range: f64) -> [f64; 8] {
    let mut r = [0.0; 8];
    ray_readings_v::<Avx2>(walls, p, &fan.dx, &fan.dy, range).store(&mut r);
    match fan.n {
        0..=4 => {}
        // The maze robot's fifth ray alone: the scalar ray (the same bits)
        // skips a vector of four lanes with three unused; 0.9% fewer
        // instructions in two rooms (`docs/performance.md` section 6).
        5 => r[4] = ray_reading(walls, p, (p.0 + fan.dx[4], p.1 + fan.dy[4]), range),
        _ => ray_readings_v::<Avx2>(walls, p, &fan.dx[4..], &fan.dy[4..], range).store(&mut r[4..]),
    }
    r
}

/// [`ray_reading`] in `V::W` lanes: lane i is the ray from `p` to `p + (dx[i], dy[i])`.
#[inline(always)]
fn ray_readings_v<V: Simd>(walls: &[Wall], p: Point, dx: &[f64], dy: &[f64], range: f64) -> V {
    let (px, py) = (V::splat(p.0), V::splat(p.1));
    let (c, d) = (p, (px.add(V::load(dx)), py.add(V::load(dy))));
    let (dcx, dcy) = (d.0.sub(V::splat(c.0)), d.1.sub(V::splat(c.1)));
    let (zero, one) = (V::splat(0.0), V::splat(1.0));
    let mut reading = V::splat(range);
    for w in walls {
        let (a, b) = (w.a, w.b);
        let (bax, bay) = (V::splat(b.0 - a.0), V::splat(b.1 - a.1));
        let (acx, acy) = (V::splat(a.0 - c.0), V::splat(a.1 - c.1));
        // bot = 0 gives r = +-inf or NaN, which fails 0 < r < 1 as the scalar skip does.
        let bot = bax.mul(dcy).sub(bay.mul(dcx));
        let r = acy.mul(dcx).sub(acx.mul(dcy)).div(bot);
        // The scalar early-outs, per wall for all lanes at once (a lane
        // that fails a test is masked out below anyway).
        let r_in = V::and(r.gt(zero), one.gt(r));
        if V::mask_bits(r_in) == 0 {
            continue;
        }
        let s = V::splat((a.1 - c.1) * (b.0 - a.0) - (a.0 - c.0) * (b.1 - a.1)).div(bot);
        let inside = V::and(r_in, V::and(s.gt(zero), one.gt(s)));
        if V::mask_bits(inside) == 0 {
            continue;
        }
        let hit = (V::splat(a.0).add(r.mul(bax)), V::splat(a.1).add(r.mul(bay)));
        let (dx, dy) = (px.sub(hit.0), py.sub(hit.1));
        let dist = dx.mul(dx).add(dy.mul(dy)).sqrt();
        reading = V::select(V::and(inside, dist.lt(reading)), dist, reading);
    }
    reading
}

/// Whether a disc of `radius` at `p` touches wall `w` (section 1).
#[inline]
pub fn touches(w: &Wall, p: Point, radius: f64) -> bool {
    let (a, b) = (w.a, w.b);
    // Outside the wall's box grown by the radius plus a unit, the answer is
    // false without the division below, and exactly so: every point the
    // test computes (the projection a + u e with u in [0, 1], or an end)
    // lies in the box, since rounding keeps a value between two doubles
    // between them; so |dx| > radius + 1 and fl(dx dx + dy dy) >= fl(r r).
    // In two rooms the cell's one listed wall is this far in 99.9% of
    // steps (`docs/performance.md` section 6, fifth round).
    let m = radius + CULL_MARGIN;
    if p.0 < a.0.min(b.0) - m
        || p.0 > a.0.max(b.0) + m
        || p.1 < a.1.min(b.1) - m
        || p.1 > a.1.max(b.1) + m
    {
        return false;
    }
    let (ex, ey) = (b.0 - a.0, b.1 - a.1);
    let u = ((p.0 - a.0) * ex + (p.1 - a.1) * ey) / (ex * ex + ey * ey);
    let r2 = radius * radius;
    let sq = |q: Point| {
        let (dx, dy) = (q.0 - p.0, q.1 - p.1);
        dx * dx + dy * dy
    };
    if (0.0..=1.0).contains(&u) {
        sq((a.0 + u * ex, a.1 + u * ey)) < r2
    } else {
        // Also a zero-length wall (u is NaN): a point obstacle.
        sq(a) < r2 || sq(b) < r2
    }
}

/// Whether a disc at `p` touches any wall.
#[inline]
pub fn collides(walls: &[Wall], p: Point, radius: f64) -> bool {
    walls.iter().any(|w| touches(w, p, radius))
}

/// A ray or disc test cannot be decided by a wall farther than its reach
/// plus this margin: rounding moves a computed hit point by ~1e-13, far less.
pub const CULL_MARGIN: f64 = 1.0;

/// The distance from `p` to the segment `w` (for culling only: a bound, not
/// an exact quantity of the simulation).
fn segment_distance(w: &Wall, p: Point) -> f64 {
    let (ex, ey) = (w.b.0 - w.a.0, w.b.1 - w.a.1);
    let len2 = ex * ex + ey * ey;
    let u = if len2 > 0.0 {
        (((p.0 - w.a.0) * ex + (p.1 - w.a.1) * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    euclid(p, (w.a.0 + u * ex, w.a.1 + u * ey))
}

/// Wall culling: a grid over the arena whose cells list, in the walls'
/// order, only the walls that a ray of length `reach` from a point in the
/// cell can touch, and apart the (fewer) walls a disc of radius at most
/// `disc_reach` can touch.
///
/// Exact: [`ray_reading`] takes the minimum of the hits closer than the
/// range, and [`collides`] asks whether any wall touches, so a wall that no
/// ray or disc can reach changes neither result, and the order of the rest
/// does not matter (the cells keep it anyway). Outside the grid every wall
/// is tested.
#[derive(Debug, Clone)]
pub struct WallGrid {
    all: Vec<Wall>,
    origin: Point,
    cell: f64,
    nx: usize,
    ny: usize,
    /// CSR offsets into `near`, one more than the cells, row by row.
    offsets: Vec<u32>,
    near: Vec<Wall>,
    /// The same for discs (collisions), whose reach is shorter than a ray's.
    disc_offsets: Vec<u32>,
    near_disc: Vec<Wall>,
}

impl WallGrid {
    /// The grid of `walls` for rays out to `reach` and discs of radius
    /// `disc_reach`, with square cells of side `cell`.
    pub fn new(walls: &[Wall], reach: f64, disc_reach: f64, cell: f64) -> WallGrid {
        let reach = reach.max(disc_reach);
        let (mut lo, mut hi) = (
            (f64::INFINITY, f64::INFINITY),
            (f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for w in walls {
            for q in [w.a, w.b] {
                lo = (lo.0.min(q.0), lo.1.min(q.1));
                hi = (hi.0.max(q.0), hi.1.max(q.1));
            }
        }
        if walls.is_empty() {
            return WallGrid {
                all: Vec::new(),
                origin: (0.0, 0.0),
                cell,
                nx: 0,
                ny: 0,
                offsets: vec![0],
                near: Vec::new(),
                disc_offsets: vec![0],
                near_disc: Vec::new(),
            };
        }
        // Past the walls' box by the reach, every cell would list nothing
        // new: points farther out fall back to every wall.
        let origin = (lo.0 - reach, lo.1 - reach);
        let nx = ((hi.0 + reach - origin.0) / cell).ceil() as usize + 1;
        let ny = ((hi.1 + reach - origin.1) / cell).ceil() as usize + 1;
        let half_diagonal = cell * std::f64::consts::SQRT_2 / 2.0;
        let center = |i: usize, j: usize| {
            (
                origin.0 + (i as f64 + 0.5) * cell,
                origin.1 + (j as f64 + 0.5) * cell,
            )
        };
        let within =
            |w: &Wall, c: Point, r: f64| segment_distance(w, c) <= r + half_diagonal + CULL_MARGIN;
        // Per cell, the walls in reach, in the walls' order. Each wall is
        // tested only on the cells around its box: a centre farther than
        // the reach (plus a cell and a unit, far above rounding) from the
        // box is farther than that from the segment, so the predicate is
        // false there and the lists are those of testing every cell.
        let pad = reach + half_diagonal + CULL_MARGIN + cell + 1.0;
        let index =
            |v: f64, o: f64, n: usize| (((v - o) / cell).floor().max(0.0) as usize).min(n - 1);
        let boxes: Vec<(usize, usize, usize, usize)> = walls
            .iter()
            .map(|w| {
                (
                    index(w.a.0.min(w.b.0) - pad, origin.0, nx),
                    index(w.a.0.max(w.b.0) + pad, origin.0, nx),
                    index(w.a.1.min(w.b.1) - pad, origin.1, ny),
                    index(w.a.1.max(w.b.1) + pad, origin.1, ny),
                )
            })
            .collect();
        let (mut offsets, mut disc_offsets) = (vec![0u32], vec![0u32]);
        let (mut near, mut near_disc) = (Vec::new(), Vec::new());
        for j in 0..ny {
            for i in 0..nx {
                let c = center(i, j);
                for (w, &(i0, i1, j0, j1)) in walls.iter().zip(&boxes) {
                    if (i0..=i1).contains(&i) && (j0..=j1).contains(&j) && within(w, c, reach) {
                        near.push(*w);
                        // A subset of the ray list (disc_reach <= reach), in its order.
                        if within(w, c, disc_reach) {
                            near_disc.push(*w);
                        }
                    }
                }
                offsets.push(near.len() as u32);
                disc_offsets.push(near_disc.len() as u32);
            }
        }
        WallGrid {
            all: walls.to_vec(),
            origin,
            cell,
            nx,
            ny,
            offsets,
            near,
            disc_offsets,
            near_disc,
        }
    }

    /// The cell of `p`, if inside the grid.
    #[inline(always)]
    fn cell_of(&self, p: Point) -> Option<usize> {
        let fx = (p.0 - self.origin.0) / self.cell;
        let fy = (p.1 - self.origin.1) / self.cell;
        // Also false for NaN.
        (fx >= 0.0 && fy >= 0.0 && fx < self.nx as f64 && fy < self.ny as f64)
            .then(|| fy as usize * self.nx + fx as usize)
    }

    /// The walls a ray from `p` must look at.
    #[inline(always)]
    pub fn near(&self, p: Point) -> &[Wall] {
        match self.cell_of(p) {
            Some(k) => &self.near[self.offsets[k] as usize..self.offsets[k + 1] as usize],
            None => &self.all,
        }
    }

    /// The walls a disc at `p` (of at most the grid's disc reach) must look at.
    #[inline(always)]
    pub fn near_disc(&self, p: Point) -> &[Wall] {
        match self.cell_of(p) {
            Some(k) => {
                &self.near_disc[self.disc_offsets[k] as usize..self.disc_offsets[k + 1] as usize]
            }
            None => &self.all,
        }
    }
}

/// Steps of an episode of duration `t` at step `dt`: run while elapsed < t,
/// elapsed += dt after each step, counted in f64 (section 1).
pub fn episode_steps(t: f64, dt: f64) -> u32 {
    let mut elapsed = 0.0;
    let mut steps = 0;
    while elapsed < t {
        steps += 1;
        elapsed += dt;
    }
    steps
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point2, Vector2};
    use parry2d_f64::query::{PointQuery, Ray, RayCast};
    use parry2d_f64::shape::Segment;

    #[test]
    fn step_counts_follow_the_f64_rule() {
        assert_eq!(episode_steps(45.0, 0.033), 1364);
        assert_eq!(episode_steps(80.0, 0.033), 2425);
        assert_eq!(episode_steps(45.0, 0.2), 225);
        assert_eq!(episode_steps(200.0, 0.1), 2001);
    }

    #[test]
    fn hand_computed_rangefinder_reading() {
        // A wall across x = 10 from y = -5 to 5; a ray from the origin along +x.
        let walls = [Wall::new(10.0, -5.0, 10.0, 5.0)];
        assert_eq!(ray_reading(&walls, (0.0, 0.0), (16.66, 0.0), 16.66), 10.0);
        // Out of range: the reading is the range.
        assert_eq!(ray_reading(&walls, (0.0, 0.0), (8.0, 0.0), 8.0), 8.0);
        // At 45 degrees the ray crosses x = 10 at y = 10, beyond the wall's end: no hit.
        assert_eq!(ray_reading(&walls, (0.0, 0.0), (14.0, 14.0), 19.8), 19.8);
        // A hit at (10, 3) from (0, 0) towards (20, 6): distance sqrt(109).
        assert_eq!(
            ray_reading(&walls, (0.0, 0.0), (20.0, 6.0), 30.0),
            109f64.sqrt()
        );
    }

    #[test]
    fn ray_reading_agrees_with_parry() {
        let walls = [
            Wall::new(0.0, 78.74, 78.74, 78.74),
            Wall::new(78.74, 0.0, 78.74, 78.74),
            crate::domain::two_rooms::WALLS[11],
        ];
        let origins = [(70.0, 70.0), (60.0, 85.0), (225.0, 650.0), (95.0, 10.0)];
        for &p in &origins {
            for k in 0..64 {
                let t = k as f64 * (std::f64::consts::TAU / 64.0);
                let range = 50.5;
                let q = (p.0 + t.cos() * range, p.1 + t.sin() * range);
                let ours = ray_reading(&walls, p, q, range);
                let ray = Ray::new(Point2::new(p.0, p.1), Vector2::new(t.cos(), t.sin()));
                let theirs = walls
                    .iter()
                    .filter_map(|w| {
                        Segment::new(Point2::new(w.a.0, w.a.1), Point2::new(w.b.0, w.b.1))
                            .cast_local_ray(&ray, range, true)
                    })
                    .fold(range, f64::min);
                assert!(
                    (ours - theirs).abs() < 1e-9,
                    "p={p:?} t={t}: ours {ours} parry {theirs}"
                );
            }
        }
    }

    #[test]
    fn collision_agrees_with_parry_distance() {
        let walls = [
            Wall::new(10.0, 0.0, 10.0, 20.0),
            Wall::new(30.0, 30.0, 30.0, 30.0),
        ];
        for i in 0..40 {
            for j in 0..40 {
                let p = (i as f64 * 1.1, j as f64 * 1.05 - 2.0);
                for w in &walls {
                    let seg = Segment::new(Point2::new(w.a.0, w.a.1), Point2::new(w.b.0, w.b.1));
                    let d = seg.distance_to_local_point(&Point2::new(p.0, p.1), true);
                    if (d - 6.5).abs() > 1e-9 {
                        assert_eq!(touches(w, p, 6.5), d < 6.5, "p={p:?} wall {w:?} d={d}");
                    }
                }
            }
        }
    }

    /// The grid's lists are those of testing every wall on every cell.
    #[test]
    fn the_grid_lists_every_wall_in_reach_of_each_cell() {
        use crate::domain::{dual_task, maze_robot, patrol, two_rooms};
        for (walls, range, radius, cell) in [
            (&patrol::PLUS_MAZE[..], patrol::RANGE, patrol::RADIUS, 8.0),
            (
                &dual_task::HALLWAY[..],
                maze_robot::RANGE,
                maze_robot::RADIUS,
                16.0,
            ),
            (
                &two_rooms::WALLS[..],
                maze_robot::RANGE,
                maze_robot::RADIUS,
                16.0,
            ),
            (
                &two_rooms::WALLS[..],
                maze_robot::RANGE,
                maze_robot::RADIUS,
                5.0,
            ),
        ] {
            let g = WallGrid::new(walls, range, radius, cell);
            let half_diagonal = cell * std::f64::consts::SQRT_2 / 2.0;
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let k = j * g.nx + i;
                    let c = (
                        g.origin.0 + (i as f64 + 0.5) * cell,
                        g.origin.1 + (j as f64 + 0.5) * cell,
                    );
                    let brute = |r: f64| -> Vec<Wall> {
                        walls
                            .iter()
                            .filter(|w| segment_distance(w, c) <= r + half_diagonal + CULL_MARGIN)
                            .copied()
                            .collect()
                    };
                    assert_eq!(
                        &g.near[g.offsets[k] as usize..g.offsets[k + 1] as usize],
                        &brute(range)[..]
                    );
                    assert_eq!(
                        &g.near_disc[g.disc_offsets[k] as usize..g.disc_offsets[k + 1] as usize],
                        &brute(radius)[..]
                    );
                }
            }
        }
    }

    /// The culled walls give the same bits as every wall, for rays and
    /// discs from points all over (and outside) each domain's arena.
    #[test]
    fn culling_changes_no_reading_and_no_collision() {
        use crate::domain::{dual_task, maze_robot, patrol, two_rooms};
        let cases: [(&[Wall], f64, f64); 3] = [
            (&patrol::PLUS_MAZE, patrol::RANGE, patrol::RADIUS),
            (&dual_task::HALLWAY, maze_robot::RANGE, maze_robot::RADIUS),
            (&two_rooms::WALLS, maze_robot::RANGE, maze_robot::RADIUS),
        ];
        let mut rng = crate::rng::RunRng::new(5);
        for (walls, range, radius) in cases {
            let grid = WallGrid::new(walls, range, radius, 8.0);
            let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
            for w in walls {
                lo = (lo.0.min(w.a.0.min(w.b.0)), lo.1.min(w.a.1.min(w.b.1)));
                hi = (hi.0.max(w.a.0.max(w.b.0)), hi.1.max(w.a.1.max(w.b.1)));
            }
            let (mut culled, mut culled_discs) = (0usize, 0usize);
            for k in 0..40_000 {
                let p = if k % 2 == 0 {
                    (
                        lo.0 - 80.0 + rng.uniform() * (hi.0 - lo.0 + 160.0),
                        lo.1 - 80.0 + rng.uniform() * (hi.1 - lo.1 + 160.0),
                    )
                } else {
                    // Near a wall, where rays hit and discs touch.
                    let w = walls[rng.below(walls.len())];
                    let u = rng.uniform();
                    let (dx, dy) = (rng.uniform() * 2.0 - 1.0, rng.uniform() * 2.0 - 1.0);
                    (
                        w.a.0 + u * (w.b.0 - w.a.0) + dx * range * 1.2,
                        w.a.1 + u * (w.b.1 - w.a.1) + dy * range * 1.2,
                    )
                };
                let near = grid.near(p);
                culled += walls.len() - near.len();
                let t = rng.uniform() * std::f64::consts::TAU;
                let q = (p.0 + t.cos() * range, p.1 + t.sin() * range);
                assert_eq!(
                    ray_reading(near, p, q, range).to_bits(),
                    ray_reading(walls, p, q, range).to_bits(),
                    "p={p:?} t={t}"
                );
                assert_eq!(collides(near, p, radius), collides(walls, p, radius));
                let discs = grid.near_disc(p);
                assert_eq!(
                    collides(discs, p, radius),
                    collides(walls, p, radius),
                    "p={p:?}"
                );
                culled_discs += near.len() - discs.len();
                // A fan of 1 to 8 rays in lanes, on every path, has each ray's bits.
                let fan = 1 + k % SINCOS_BATCH;
                let offsets: Vec<(f64, f64)> = (0..fan)
                    .map(|i| {
                        let a = t + i as f64 * 0.5;
                        (a.cos() * range, a.sin() * range)
                    })
                    .collect();
                for path in Path::available_arithmetic() {
                    let got = ray_readings_on(path, near, p, &RayFan::new(&offsets), range);
                    for (i, &(dx, dy)) in offsets.iter().enumerate() {
                        let want = ray_reading(near, p, (p.0 + dx, p.1 + dy), range);
                        assert_eq!(got[i].to_bits(), want.to_bits(), "{path:?} p={p:?} ray {i}");
                    }
                }
            }
            assert!(culled > 0, "the grid culls nothing");
            assert!(culled_discs > 0, "the disc lists cull nothing more");
        }
        assert_eq!(WallGrid::new(&[], 10.0, 5.0, 8.0).near((1.0, 2.0)), &[]);
        let grid = WallGrid::new(&patrol::PLUS_MAZE, patrol::RANGE, patrol::RADIUS, 8.0);
        assert_eq!(grid.near((f64::NAN, 3.0)), &patrol::PLUS_MAZE);
        assert_eq!(grid.near((1e9, 3.0)), &patrol::PLUS_MAZE);
    }

    #[test]
    fn wrap_keeps_headings_in_range() {
        use std::f64::consts::PI;
        assert_eq!(wrap(PI), PI);
        assert_eq!(wrap(-PI), -PI);
        assert_eq!(wrap(1.5 * PI), 1.5 * PI - 2.0 * PI);
        assert_eq!(wrap(-7.0), -7.0 + 2.0 * PI);
        assert_eq!(wrap(4.71), 4.71 - PI * 2.0);
    }
}
