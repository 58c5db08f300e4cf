//! World geometry with the exact formulas of `spec/domains.md` section 1.
//!
//! The rangefinder and collision tests are written out by hand, in the
//! spec's operation order, because that order fixes the rounding and the
//! goldens depend on it; parry2d-f64 computes the same quantities with other
//! operation orders (and so other last bits), so it serves as the
//! independent check in this module's tests rather than in the hot loop.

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
        let r_top = (a.1 - c.1) * dcx - (a.0 - c.0) * dcy;
        let s_top = (a.1 - c.1) * (b.0 - a.0) - (a.0 - c.0) * (b.1 - a.1);
        let bot = (b.0 - a.0) * dcy - (b.1 - a.1) * dcx;
        if bot == 0.0 {
            continue;
        }
        let r = r_top / bot;
        let s = s_top / bot;
        if r > 0.0 && r < 1.0 && s > 0.0 && s < 1.0 {
            let hit = (a.0 + r * (b.0 - a.0), a.1 + r * (b.1 - a.1));
            let dist = euclid(p, hit);
            if dist < reading {
                reading = dist;
            }
        }
    }
    reading
}

/// Whether a disc of `radius` at `p` touches wall `w` (section 1).
#[inline]
pub fn touches(w: &Wall, p: Point, radius: f64) -> bool {
    let (a, b) = (w.a, w.b);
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
