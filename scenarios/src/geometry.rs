//! Plane geometry shared by every part of bench: points, polylines, oriented boxes.
//!
//! World coordinates are metres in f64 (real logs sit far from the origin); box overlap tests
//! are done by parry2d in f32 *relative to the first box*, so precision does not depend on
//! where in the world the boxes are.

use serde::{Deserialize, Serialize};

/// A point or a vector in the plane, in metres (or m/s for velocities).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// East / map x, m.
    pub x: f64,
    /// North / map y, m.
    pub y: f64,
}

impl Point {
    /// A point from its coordinates.
    #[inline]
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    /// The unit vector of heading `yaw_rad`.
    #[inline]
    pub fn from_heading(yaw_rad: f64) -> Self {
        Self::new(yaw_rad.cos(), yaw_rad.sin())
    }
    /// Euclidean length.
    #[inline]
    pub fn norm(self) -> f64 {
        (self.x * self.x + self.y * self.y).sqrt()
    }
    /// Squared length (cheaper than [`Point::norm`] for comparisons).
    #[inline]
    pub fn norm2(self) -> f64 {
        self.x * self.x + self.y * self.y
    }
    /// Distance to another point.
    #[inline]
    pub fn distance(self, other: Point) -> f64 {
        (self - other).norm()
    }
    /// Dot product.
    #[inline]
    pub fn dot(self, other: Point) -> f64 {
        self.x * other.x + self.y * other.y
    }
    /// z of the cross product: > 0 when `other` is to the left of `self`.
    #[inline]
    pub fn cross(self, other: Point) -> f64 {
        self.x * other.y - self.y * other.x
    }
    /// This vector turned 90° to the left.
    #[inline]
    pub fn perp_left(self) -> Point {
        Point::new(-self.y, self.x)
    }
    /// Heading of this vector, rad.
    #[inline]
    pub fn heading(self) -> f64 {
        self.y.atan2(self.x)
    }
}

impl std::ops::Add for Point {
    type Output = Point;
    #[inline]
    fn add(self, o: Point) -> Point {
        Point::new(self.x + o.x, self.y + o.y)
    }
}
impl std::ops::Sub for Point {
    type Output = Point;
    #[inline]
    fn sub(self, o: Point) -> Point {
        Point::new(self.x - o.x, self.y - o.y)
    }
}
impl std::ops::Mul<f64> for Point {
    type Output = Point;
    #[inline]
    fn mul(self, k: f64) -> Point {
        Point::new(self.x * k, self.y * k)
    }
}

/// Wraps an angle to (-π, π].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    // `a % 2π` is `a` itself when |a| < 2π (the remainder is exact), as for the difference of
    // two wrapped angles: the division is skipped, the result is the same to the bit.
    let mut r = if a.abs() < two_pi { a } else { a % two_pi };
    if r <= -std::f64::consts::PI {
        r += two_pi;
    } else if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// Length of a polyline, m.
pub fn polyline_length(points: &[Point]) -> f64 {
    points.windows(2).map(|w| w[0].distance(w[1])).sum()
}

/// Distance from `p` to the segment `a`–`b`, and the parameter in [0, 1] of the nearest point.
pub fn point_segment_distance(p: Point, a: Point, b: Point) -> (f64, f64) {
    let (q, t) = closest_on_segment(p, a, b);
    (q.distance(p), t)
}

/// The point of segment `a`–`b` nearest to `p`, and its parameter t ∈ [0, 1].
fn closest_on_segment(p: Point, a: Point, b: Point) -> (Point, f64) {
    let ab = b - a;
    let len2 = ab.dot(ab);
    let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (a + ab * t, t)
}

/// Smallest distance from `p` to a polyline (a single point counts as a polyline).
pub fn point_polyline_distance(p: Point, points: &[Point]) -> f64 {
    match points {
        [] => f64::INFINITY,
        [only] => only.distance(p),
        // The nearest squared distance, then one square root: the same number as the smallest
        // of the distances, since the square root is correctly rounded and monotone.
        _ => points
            .windows(2)
            .map(|w| (closest_on_segment(p, w[0], w[1]).0 - p).norm2())
            .fold(f64::INFINITY, f64::min)
            .sqrt(),
    }
}

/// `n` points evenly spaced by arc length along a polyline, its ends included (a single point
/// repeats; an empty polyline gives the origin).
pub fn resample(pts: &[Point], n: usize) -> Vec<Point> {
    if pts.len() < 2 || n < 2 {
        return vec![pts.first().copied().unwrap_or_default(); n];
    }
    // One walk along the polyline (the samples' arc lengths only grow), with the arithmetic of
    // `Path::pose_at` (cumulative lengths summed segment by segment), so the points are the same
    // to the bit, without building a `Path` (vertex headings, three vectors) per call.
    let length = pts.windows(2).fold(0.0, |s, w| s + w[0].distance(w[1]));
    let mut out = Vec::with_capacity(n);
    let (mut i, mut start) = (0usize, 0.0f64);
    let mut end = pts[0].distance(pts[1]);
    for k in 0..n {
        let s = (length * k as f64 / (n - 1) as f64).clamp(0.0, length);
        while i + 2 < pts.len() && end < s {
            i += 1;
            start = end;
            end = start + pts[i].distance(pts[i + 1]);
        }
        let seg = end - start;
        let t = if seg > 0.0 { (s - start) / seg } else { 0.0 };
        out.push(pts[i] + (pts[i + 1] - pts[i]) * t);
    }
    out
}

/// Whether `p` lies inside the simple polygon `poly` (even-odd rule; the closing edge is implied).
pub fn point_in_polygon(p: Point, poly: &[Point]) -> bool {
    let mut inside = false;
    let n = poly.len();
    if n < 3 {
        return false;
    }
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// A polyline with its cumulative arc length, for sampling poses by distance along it.
#[derive(Clone, Debug)]
pub struct Path {
    points: Vec<Point>,
    cumulative: Vec<f64>,
    headings: Vec<f64>,
}

/// A position and heading on a [`Path`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathPose {
    /// Position, m.
    pub position: Point,
    /// Heading, rad: interpolated between the vertex headings of the segment.
    pub heading: f64,
    /// Index of the segment that holds the pose (a hint for the next, nearby lookup).
    pub segment: usize,
}

impl Path {
    /// A path through `points` (at least two, distinct consecutive points expected).
    pub fn new(points: Vec<Point>) -> Self {
        let mut cumulative = Vec::with_capacity(points.len());
        let mut s = 0.0;
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                s += points[i - 1].distance(*p);
            }
            cumulative.push(s);
        }
        // Heading at each vertex: the mean direction of the segments that meet there, so that
        // headings interpolated along the path turn smoothly instead of jumping at vertices.
        let n = points.len();
        let unit = |i: usize| {
            let d = points[i + 1] - points[i];
            d * (1.0 / d.norm().max(1e-12))
        };
        let headings = (0..n)
            .map(|i| match (i, n) {
                (_, 0..=1) => 0.0,
                (0, _) => unit(0).heading(),
                (i, n) if i == n - 1 => unit(n - 2).heading(),
                (i, _) => (unit(i - 1) + unit(i)).heading(),
            })
            .collect();
        Self { points, cumulative, headings }
    }
    /// Total length, m.
    pub fn length(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }
    /// The points of the path.
    pub fn points(&self) -> &[Point] {
        &self.points
    }
    /// The pose at arc length `s` (clamped to the path), starting the segment search at `hint`.
    pub fn pose_at(&self, s: f64, hint: usize) -> PathPose {
        let n = self.points.len();
        debug_assert!(n >= 2);
        let s = s.clamp(0.0, self.length());
        let mut i = hint.min(n - 2);
        while i > 0 && self.cumulative[i] > s {
            i -= 1;
        }
        while i + 2 < n && self.cumulative[i + 1] < s {
            i += 1;
        }
        let (a, b) = (self.points[i], self.points[i + 1]);
        let seg = self.cumulative[i + 1] - self.cumulative[i];
        let t = if seg > 0.0 { (s - self.cumulative[i]) / seg } else { 0.0 };
        let (h0, h1) = (self.headings[i], self.headings[i + 1]);
        PathPose { position: a + (b - a) * t, heading: wrap_angle(h0 + wrap_angle(h1 - h0) * t), segment: i }
    }
    /// Arc length of the point of the path nearest to `p`, and the distance to it (the first
    /// nearest segment where several are equally near).
    ///
    /// Segments that cannot be nearer than the best so far are skipped by a cheap bound (no point
    /// of a segment is farther from its midpoint than half its length): a first pass finds the
    /// smallest distance, a second the first segment at it, so the answer is the one a plain scan
    /// of every segment gives, bit for bit.
    pub fn project(&self, p: Point) -> (f64, f64) {
        let segments = self.points.len().saturating_sub(1);
        let cannot_reach = |i: usize, best: f64| {
            let half = 0.5 * (self.cumulative[i + 1] - self.cumulative[i]);
            let reach = half + best;
            (p - (self.points[i] + self.points[i + 1]) * 0.5).norm2() > reach * reach * (1.0 + 1e-9) + 1e-9
        };
        let mut nearest = f64::INFINITY;
        for i in 0..segments {
            if !cannot_reach(i, nearest) {
                nearest = nearest.min(point_segment_distance(p, self.points[i], self.points[i + 1]).0);
            }
        }
        for i in 0..segments {
            if cannot_reach(i, nearest) {
                continue;
            }
            let (d, t) = point_segment_distance(p, self.points[i], self.points[i + 1]);
            if d == nearest {
                let seg = self.cumulative[i + 1] - self.cumulative[i];
                return (self.cumulative[i] + t * seg, d);
            }
        }
        (0.0, f64::INFINITY)
    }
}

/// The coordinate axis along which a set of points spreads most: a sweep along it prunes best
/// (a path that runs north has all its x alike).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SweepAxis {
    /// Sort and prune by x.
    X,
    /// Sort and prune by y.
    Y,
}

/// The axis-aligned bounding box of `points`, `[min x, min y, max x, max y]` (infinities, min
/// above max, when there are none).
pub fn bounding_box(points: impl Iterator<Item = Point>) -> [f64; 4] {
    points.fold(EMPTY_BOX, |b, p| [b[0].min(p.x), b[1].min(p.y), b[2].max(p.x), b[3].max(p.y)])
}

/// The box that holds nothing: the start of a union, farther than any reach from every point.
pub const EMPTY_BOX: [f64; 4] = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];

/// The smallest box holding every box of `boxes` ([`EMPTY_BOX`] for none).
pub fn box_union(boxes: &[[f64; 4]]) -> [f64; 4] {
    boxes.iter().fold(EMPTY_BOX, |u, b| [u[0].min(b[0]), u[1].min(b[1]), u[2].max(b[2]), u[3].max(b[3])])
}

impl SweepAxis {
    /// The axis of the larger spread of `points` (x on a tie).
    pub fn of(points: impl Iterator<Item = Point>) -> Self {
        let b = bounding_box(points);
        if b[3] - b[1] > b[2] - b[0] {
            SweepAxis::Y
        } else {
            SweepAxis::X
        }
    }

    /// The coordinate of `p` along the axis.
    pub fn coord(self, p: Point) -> f64 {
        match self {
            SweepAxis::X => p.x,
            SweepAxis::Y => p.y,
        }
    }
}

/// A distance `d` widened by the slack that rounding needs: a box whose computed gap from a
/// point is beyond `rounding_reach(d)` holds nothing whose computed distance is `d` or less
/// (for coordinates up to about 10⁶ m from the origin, as real logs have).
pub fn rounding_reach(d: f64) -> f64 {
    d * (1.0 + 1e-9) + 1e-9
}

/// The square of [`rounding_reach`], to compare with [`box_gap2`].
fn rounding_reach2(d: f64) -> f64 {
    let r = rounding_reach(d);
    r * r
}

/// Segments per run in [`segment_runs`].
pub const SEGMENT_RUN: usize = 8;

/// The bounding boxes of a polyline's segments in runs of [`SEGMENT_RUN`] consecutive ones (none
/// for fewer than two points), for [`point_polyline_distance_within`].
pub fn segment_runs(points: &[Point]) -> impl Iterator<Item = [f64; 4]> + '_ {
    let segments = points.len().saturating_sub(1);
    (0..segments.div_ceil(SEGMENT_RUN)).map(move |k| bounding_box(run_points(points, k).iter().copied()))
}

/// The end points of the segments of run `k` of a polyline of at least two points.
fn run_points(points: &[Point], k: usize) -> &[Point] {
    let last = ((k + 1) * SEGMENT_RUN).min(points.len() - 1);
    &points[k * SEGMENT_RUN..=last]
}

/// [`point_polyline_distance`] where it is at most `radius_m`, else `None`, to the bit. `runs`
/// are the polyline's [`segment_runs`]: the run whose box is nearest is measured first, then only
/// the runs and segments whose boxes come within the nearest distance so far (or the radius).
pub fn point_polyline_distance_within(p: Point, points: &[Point], runs: &[[f64; 4]], radius_m: f64) -> Option<f64> {
    if points.len() < 2 {
        let d = point_polyline_distance(p, points);
        return (d <= radius_m).then_some(d);
    }
    debug_assert_eq!(runs.len(), (points.len() - 1).div_ceil(SEGMENT_RUN), "runs are the polyline's segment_runs");
    // The least squared distance so far (NaNs never win, as in the plain fold), and how far a
    // box may be to hold anything that still matters.
    let mut nearest2 = f64::INFINITY;
    let mut limit2 = rounding_reach2(radius_m);
    let measure = |k: usize, nearest2: &mut f64, limit2: &mut f64| {
        for w in run_points(points, k).windows(2) {
            if box_gap2(&bounding_box(w.iter().copied()), p) > *limit2 {
                continue;
            }
            let d2 = (closest_on_segment(p, w[0], w[1]).0 - p).norm2();
            if d2 < *nearest2 {
                *nearest2 = d2;
                *limit2 = limit2.min(rounding_reach2(d2.sqrt()));
            }
        }
    };
    let first = (0..runs.len()).min_by(|a, b| box_gap2(&runs[*a], p).total_cmp(&box_gap2(&runs[*b], p)))?;
    measure(first, &mut nearest2, &mut limit2);
    for (k, b) in runs.iter().enumerate() {
        if k != first && box_gap2(b, p) <= limit2 {
            measure(k, &mut nearest2, &mut limit2);
        }
    }
    let d = nearest2.sqrt();
    (d <= radius_m).then_some(d)
}

/// [`Path::project`] for many queries against one path: the segments in runs of
/// [`PathProjector::RUN`] consecutive ones, each run and each segment with its bounding box. A
/// query measures the run whose box is nearest first, then only the runs and the segments whose
/// box can come within the nearest distance found. The answers are [`Path::project`]'s, bit for
/// bit (same arithmetic, same first-nearest rule), for a few box tests per run instead of a
/// distance per segment.
pub struct PathProjector<'a> {
    path: &'a Path,
    /// Bounding box of each segment, `[min x, min y, max x, max y]`.
    segments: Vec<[f64; 4]>,
    /// Bounding box of each run of segments.
    runs: Vec<[f64; 4]>,
}

/// The squared distance from `p` to the box `b` (`[min x, min y, max x, max y]`): never more
/// than the squared distance to anything inside it.
pub fn box_gap2(b: &[f64; 4], p: Point) -> f64 {
    let dx = (b[0] - p.x).max(p.x - b[2]).max(0.0);
    let dy = (b[1] - p.y).max(p.y - b[3]).max(0.0);
    dx * dx + dy * dy
}

impl<'a> PathProjector<'a> {
    /// Segments per run.
    pub const RUN: usize = 16;

    /// The index of `path`.
    pub fn new(path: &'a Path) -> Self {
        // A segment with the same two ends as the one before it (a logged ego standing still
        // repeats its position) gets the same distance from the same arithmetic, and the
        // earlier one wins the tie, so it can never be the answer: its box is left empty.
        let segments: Vec<[f64; 4]> = path
            .points
            .windows(2)
            .enumerate()
            .map(|(i, w)| {
                let repeat = i > 0 && w[0] == path.points[i - 1] && w[1] == w[0];
                if repeat {
                    EMPTY_BOX
                } else {
                    bounding_box(w.iter().copied())
                }
            })
            .collect();
        let runs = segments.chunks(Self::RUN).map(box_union).collect();
        PathProjector { path, segments, runs }
    }

    /// What [`Path::project`] gives for `p`.
    pub fn project(&self, p: Point) -> (f64, f64) {
        self.project_from(p, &mut None)
    }

    /// [`PathProjector::project`] along a trajectory: `hint` carries the segment of the last
    /// answer, which is measured first, so its distance bounds the search from the start (a
    /// trajectory's next point is mostly nearest to the same segment or the next), and it is
    /// left there with this answer's. The answer is the same whatever the hint.
    pub fn project_from(&self, p: Point, hint: &mut Option<usize>) -> (f64, f64) {
        let path = self.path;
        // The reach of the nearest distance so far, squared, with slack for rounding (of the
        // distances and of the bounds): a box beyond it holds only segments farther than the
        // nearest found, which can neither be nearer nor tie.
        // The nearest distance so far and the first segment (in path order) at it, with its
        // `t`: the plain scan's rule, whatever order the segments are measured in.
        let mut nearest = (f64::INFINITY, None::<(usize, f64)>);
        let measure_run = |k: usize, nearest: &mut (f64, Option<(usize, f64)>)| {
            let first = k * Self::RUN;
            for (i, b) in self.segments.iter().enumerate().skip(first).take(Self::RUN) {
                if box_gap2(b, p) > rounding_reach2(nearest.0) {
                    continue;
                }
                let (d, t) = point_segment_distance(p, path.points[i], path.points[i + 1]);
                if d < nearest.0 || (d == nearest.0 && nearest.1.is_none_or(|f| i < f.0)) {
                    *nearest = (d, Some((i, t)));
                }
            }
        };
        // The hinted segment first (a real one: the last answer is never an empty box); measured
        // again with its run, it changes nothing there.
        if let Some(i) = hint.filter(|&i| i < self.segments.len() && self.segments[i] != EMPTY_BOX) {
            let (d, t) = point_segment_distance(p, path.points[i], path.points[i + 1]);
            if d < nearest.0 {
                nearest = (d, Some((i, t)));
            }
        }
        let hinted = nearest.1.is_some();
        let start = if hinted {
            None
        } else {
            (0..self.runs.len()).min_by(|a, b| box_gap2(&self.runs[*a], p).total_cmp(&box_gap2(&self.runs[*b], p)))
        };
        if let Some(start) = start {
            measure_run(start, &mut nearest);
        }
        for k in (0..self.runs.len()).filter(|k| Some(*k) != start) {
            if box_gap2(&self.runs[k], p) <= rounding_reach2(nearest.0) {
                measure_run(k, &mut nearest);
            }
        }
        *hint = nearest.1.map(|(i, _)| i);
        let found = match nearest.1 {
            Some((i, t)) => {
                let seg = path.cumulative[i + 1] - path.cumulative[i];
                (path.cumulative[i] + t * seg, nearest.0)
            }
            None => (0.0, f64::INFINITY),
        };
        debug_assert!(!hinted || found == self.project_from(p, &mut None), "the hint changes no answer");
        found
    }
}

/// An oriented rectangle: a vehicle's or a pedestrian's footprint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    /// Centre, m.
    pub center: Point,
    /// Heading of the length axis, rad.
    pub yaw: f64,
    /// Extent along the heading, m.
    pub length: f64,
    /// Extent across the heading, m.
    pub width: f64,
}

impl OrientedBox {
    /// Radius of the circle around the centre that holds the whole box.
    pub fn bounding_radius(&self) -> f64 {
        0.5 * (self.length * self.length + self.width * self.width).sqrt()
    }

    /// The four corners, counter-clockwise from front-left.
    pub fn corners(&self) -> [Point; 4] {
        let heading = Point::from_heading(self.yaw);
        let f = heading * (0.5 * self.length);
        let l = heading.perp_left() * (0.5 * self.width);
        let c = self.center;
        [c + f + l, c - f + l, c - f - l, c + f - l]
    }

    /// Whether the two boxes overlap (touching counts). Uses parry2d's cuboid test on the pose
    /// of `other` relative to `self`.
    pub fn overlaps(&self, other: &OrientedBox) -> bool {
        if self.center.distance(other.center) > self.bounding_radius() + other.bounding_radius() {
            return false;
        }
        MovingPair::new(self, other).overlaps_at(self.center, other.center)
    }
}

/// Overlap tests of two boxes whose centres move while their headings and sizes stay (a
/// constant-velocity projection): the rotations are made once, and each test is
/// [`OrientedBox::overlaps`] of the boxes at the given centres, to the bit.
#[derive(Clone, Copy, Debug)]
pub struct MovingPair {
    sin_cos: (f64, f64),
    rotation: parry2d::math::Rotation,
    a: parry2d::shape::Cuboid,
    b: parry2d::shape::Cuboid,
    reach: f64,
}

impl MovingPair {
    /// The pair of `a`'s and `b`'s headings and sizes (their centres are given to each test).
    pub fn new(a: &OrientedBox, b: &OrientedBox) -> Self {
        use parry2d::math::{Rotation, Vector};
        use parry2d::shape::Cuboid;
        MovingPair {
            sin_cos: a.yaw.sin_cos(),
            rotation: Rotation::new(wrap_angle(b.yaw - a.yaw) as f32),
            a: Cuboid::new(Vector::new(0.5 * a.length as f32, 0.5 * a.width as f32)),
            b: Cuboid::new(Vector::new(0.5 * b.length as f32, 0.5 * b.width as f32)),
            reach: a.bounding_radius() + b.bounding_radius(),
        }
    }

    /// Whether the boxes overlap with `a` centred at `center_a` and `b` at `center_b`.
    pub fn overlaps_at(&self, center_a: Point, center_b: Point) -> bool {
        if center_a.distance(center_b) > self.reach {
            return false;
        }
        let d = center_b - center_a;
        let (s, c) = self.sin_cos;
        // `b`'s centre in the frame of `a`.
        let local = parry2d::math::Vector::new((c * d.x + s * d.y) as f32, (-s * d.x + c * d.y) as f32);
        let pos12 = parry2d::math::Pose::from_parts(local, self.rotation);
        parry2d::query::details::intersection_test_cuboid_cuboid(&pos12, &self.a, &self.b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_is_the_remainder_form_to_the_bit() {
        let plain = |a: f64| {
            let mut r = a % std::f64::consts::TAU;
            if r <= -std::f64::consts::PI {
                r += std::f64::consts::TAU;
            } else if r > std::f64::consts::PI {
                r -= std::f64::consts::TAU;
            }
            r
        };
        let mut rng = crate::rng::Rng::new(6);
        let tau = std::f64::consts::TAU;
        let mut angles =
            vec![0.0, -0.0, std::f64::consts::PI, -std::f64::consts::PI, tau, -tau, f64::NAN, f64::INFINITY];
        for k in 0..22_000 {
            // Within a few ulps of ±2π (where the two forms could part), then anywhere.
            let near = tau * [1.0, -1.0][rng.below(2)] + rng.uniform(-1e-12, 1e-12);
            angles.push(if k < 2000 { near } else { rng.uniform(-40.0, 40.0) });
        }
        for a in angles {
            assert_eq!(wrap_angle(a).to_bits(), plain(a).to_bits(), "at {a:e}");
        }
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        for k in -20..20 {
            let a = k as f64 * 0.7;
            let w = wrap_angle(a);
            assert!(w > -std::f64::consts::PI - 1e-12 && w <= std::f64::consts::PI + 1e-12);
            assert!(((a - w) / std::f64::consts::TAU).round() * std::f64::consts::TAU - (a - w) < 1e-9);
        }
    }

    #[test]
    fn boxes_overlap_only_when_they_touch() {
        let a = OrientedBox { center: Point::new(1000.0, -2000.0), yaw: 0.3, length: 4.0, width: 2.0 };
        let mut b = OrientedBox { center: a.center + Point::from_heading(0.3) * 3.9, ..a };
        assert!(a.overlaps(&b));
        b.center = a.center + Point::from_heading(0.3) * 4.1;
        assert!(!a.overlaps(&b));
        // Rotated 90°: reaches 1 m (half width) + 2 m (half length) along a's heading.
        b.yaw = 0.3 + std::f64::consts::FRAC_PI_2;
        b.center = a.center + Point::from_heading(0.3) * 2.9;
        assert!(a.overlaps(&b));
        b.center = a.center + Point::from_heading(0.3) * 3.1;
        assert!(!a.overlaps(&b));
    }

    #[test]
    fn path_pose_and_projection_agree() {
        let p = Path::new(vec![Point::new(0.0, 0.0), Point::new(10.0, 0.0), Point::new(10.0, 10.0)]);
        assert!((p.length() - 20.0).abs() < 1e-12);
        let pose = p.pose_at(15.0, 0);
        assert!((pose.position.x - 10.0).abs() < 1e-12 && (pose.position.y - 5.0).abs() < 1e-12);
        // Halfway between the corner (45°) and the end (90°).
        assert!((pose.heading - 3.0 * std::f64::consts::FRAC_PI_8).abs() < 1e-12);
        assert!((p.pose_at(10.0, 1).heading - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!(p.pose_at(2.0, 0).heading.abs() < std::f64::consts::FRAC_PI_4);
        let (s, d) = p.project(Point::new(11.0, 5.0));
        assert!((s - 15.0).abs() < 1e-9 && (d - 1.0).abs() < 1e-9);
    }

    #[test]
    fn polyline_distance_is_the_smallest_segment_distance_to_the_bit() {
        let mut rng = crate::rng::Rng::new(8);
        for _ in 0..300 {
            let pts: Vec<Point> = (0..2 + rng.below(20))
                .map(|_| Point::new(rng.uniform(-60.0, 60.0).round(), rng.uniform(-60.0, 60.0)))
                .collect();
            let q = Point::new(rng.uniform(-90.0, 90.0), rng.uniform(-90.0, 90.0));
            let want = pts.windows(2).map(|w| point_segment_distance(q, w[0], w[1]).0).fold(f64::INFINITY, f64::min);
            assert_eq!(point_polyline_distance(q, &pts), want);
        }
    }

    #[test]
    fn pruned_polyline_distance_is_the_plain_one_within_the_radius() {
        let mut rng = crate::rng::Rng::new(12);
        for case in 0..400 {
            let origin = if case % 3 == 0 { Point::new(-2.7e5, 1.9e6) } else { Point::default() };
            let mut q = origin + Point::new(rng.uniform(-40.0, 40.0), rng.uniform(-40.0, 40.0));
            let mut pts = vec![q];
            for _ in 0..rng.below(60) {
                // Repeated vertices, now and then a damaged (NaN) one.
                if rng.chance(0.03) {
                    pts.push(Point::new(f64::NAN, q.y));
                    continue;
                }
                if !rng.chance(0.2) {
                    q = q + Point::new(rng.uniform(-5.0, 5.0).round(), rng.uniform(-5.0, 5.0));
                }
                pts.push(q);
            }
            let runs: Vec<[f64; 4]> = segment_runs(&pts).collect();
            for _ in 0..30 {
                let p = origin + Point::new(rng.uniform(-90.0, 90.0), rng.uniform(-90.0, 90.0));
                let radius = [35.0, rng.uniform(0.0, 50.0), 0.0][rng.below(3)];
                let plain = point_polyline_distance(p, &pts);
                let want = (plain <= radius).then_some(plain);
                assert_eq!(point_polyline_distance_within(p, &pts, &runs, radius), want, "case {case}, {p:?}");
            }
        }
    }

    #[test]
    fn point_in_polygon_square() {
        let sq = [Point::new(0.0, 0.0), Point::new(2.0, 0.0), Point::new(2.0, 2.0), Point::new(0.0, 2.0)];
        assert!(point_in_polygon(Point::new(1.0, 1.0), &sq));
        assert!(!point_in_polygon(Point::new(3.0, 1.0), &sq));
    }

    #[test]
    fn resample_gives_the_points_of_path_pose_at_to_the_bit() {
        let mut rng = crate::rng::Rng::new(3);
        for _ in 0..200 {
            let m = 2 + rng.below(30);
            let mut p = Point::new(rng.uniform(-500.0, 500.0), rng.uniform(-500.0, 500.0));
            let mut pts = vec![p];
            for _ in 1..m {
                // Some repeated vertices (zero-length segments) among them.
                if !rng.chance(0.1) {
                    p = p + Point::new(rng.uniform(-7.0, 7.0), rng.uniform(-7.0, 7.0));
                }
                pts.push(p);
            }
            let n = 2 + rng.below(40);
            let path = Path::new(pts.clone());
            let want: Vec<Point> =
                (0..n).map(|i| path.pose_at(path.length() * i as f64 / (n - 1) as f64, 0).position).collect();
            assert_eq!(resample(&pts, n), want);
        }
    }

    #[test]
    fn project_is_the_plain_scan_of_every_segment_to_the_bit() {
        let plain = |path: &Path, p: Point| {
            let mut best = (0.0, f64::INFINITY);
            for i in 0..path.points.len().saturating_sub(1) {
                let (d, t) = point_segment_distance(p, path.points[i], path.points[i + 1]);
                if d < best.1 {
                    let seg = path.cumulative[i + 1] - path.cumulative[i];
                    best = (path.cumulative[i] + t * seg, d);
                }
            }
            best
        };
        let mut rng = crate::rng::Rng::new(5);
        for case in 0..300 {
            // Far from the origin in some cases (real logs' world offsets), with loops back over
            // itself (equally near segments) and repeated vertices.
            let origin = if case % 3 == 0 { Point::new(4.2e5, -3.1e6) } else { Point::default() };
            let mut q = origin;
            let mut pts = vec![q];
            for _ in 0..1 + rng.below(80) {
                // Standing still for a while now and then: runs of the same vertex.
                if !rng.chance(0.25) {
                    q = q + Point::new(rng.uniform(-6.0, 6.0).round(), rng.uniform(-6.0, 6.0).round());
                }
                pts.push(q);
            }
            let path = Path::new(pts);
            let projector = PathProjector::new(&path);
            // One hint carried over all the points (far apart or a step apart): any hint gives
            // the plain answer.
            let (mut hint, mut walker) = (None, origin);
            for _ in 0..30 {
                let p = origin + Point::new(rng.uniform(-60.0, 60.0), rng.uniform(-60.0, 60.0));
                assert_eq!(path.project(p), plain(&path, p), "case {case}");
                assert_eq!(projector.project(p), plain(&path, p), "case {case}, projector");
                assert_eq!(projector.project_from(p, &mut hint), plain(&path, p), "case {case}, hinted");
                walker = walker + Point::new(rng.uniform(-1.5, 2.0), rng.uniform(-1.5, 2.0));
                assert_eq!(projector.project_from(walker, &mut hint), plain(&path, walker), "case {case}, walked");
            }
        }
    }
}
