//! The logged paths of the tracks that move: where a vehicle (or an `other` track) drove, frame
//! by frame from its first sighting to its last, with its arc length and a coarse path of chords.
//! Reactive agents follow these paths (the harness's `agents`); they depend on the scene alone,
//! so a scene finds them once ([`Scene::moving_paths`]) for every closed loop run on it.

use crate::geometry::{bounding_box, box_union, Point};
use crate::{AgentKind, Extent, Scene};

/// One moving track's logged path.
#[derive(Clone, Debug)]
pub struct LoggedPath {
    /// The track.
    pub track_id: u64,
    /// Its box at its first sighting.
    pub extent: Extent,
    /// Its first frame in the log.
    pub first: usize,
    /// Row of the track in the logged frame `first + k`, `None` where the log misses it.
    pub rows: Vec<Option<u32>>,
    /// Logged position per frame from `first` (a gap interpolated between its ends).
    pub points: Vec<Point>,
    /// Logged yaw per frame from `first` (a gap holds the last seen).
    pub yaws: Vec<f64>,
    /// Arc length of `points`, m (non-decreasing).
    pub arc: Vec<f64>,
    /// The path in chords of a few metres, for corridor tests.
    pub coarse: Vec<Coarse>,
    /// The boxes of runs of `coarse` chords, for the box of a stretch of path ahead of an agent
    /// in two look-ups instead of a scan of its chords every frame.
    pub coarse_boxes: RunBoxes,
}

/// The boxes (`[min x, min y, max x, max y]`) of every run of a sequence of boxes whose length
/// is a power of two (a sparse table): the box of any run `a..b` is the union of two of them
/// that overlap, so it is found in constant time. The union is exact (minima and maxima), so the
/// box is the same, to the bit, as that of a scan of the run.
#[derive(Clone, Debug, Default)]
pub struct RunBoxes {
    /// `levels[j][k]`: the box of the boxes `k..k + 2^j`.
    levels: Vec<Vec<[f64; 4]>>,
}

impl RunBoxes {
    /// The table of `boxes`.
    pub fn new(boxes: &[[f64; 4]]) -> Self {
        let mut levels = vec![boxes.to_vec()];
        let mut width = 1;
        while 2 * width <= boxes.len() {
            let below = levels.last().expect("level 0 is there");
            let level = (0..=boxes.len() - 2 * width).map(|k| box_union(&[below[k], below[k + width]])).collect();
            levels.push(level);
            width *= 2;
        }
        RunBoxes { levels }
    }

    /// The box of the boxes `run` (`None` for an empty run).
    ///
    /// # Panics
    /// Where `run` reaches beyond the boxes.
    pub fn of(&self, run: std::ops::Range<usize>) -> Option<[f64; 4]> {
        let n = run.end.checked_sub(run.start).filter(|n| *n > 0)?;
        let j = n.ilog2() as usize;
        let level = &self.levels[j];
        Some(box_union(&[level[run.start], level[run.end - (1 << j)]]))
    }
}

/// A scene's moving paths, found on first use ([`crate::model::Derived`]).
pub type PathsCache = crate::model::Derived<Vec<LoggedPath>>;

/// A track that never moves farther than this from where it was first seen is parked, m.
pub const PARKED_MAX_MOVE_M: f64 = 2.0;

/// Whether a track of `kind` can be a moving track here (vehicles and `other`; pedestrians
/// never are).
pub fn moving_kind(kind: AgentKind) -> bool {
    kind.is_vehicle() || kind == AgentKind::Other
}

/// Coarse segments of a logged path are at least this long, m: the corridor test scans them,
/// not every frame's point (a queue's standstill leaves hundreds of points within a metre).
pub const COARSE_SEGMENT_M: f64 = 2.0;

/// One chord of a track's coarse path: from `start` along the unit `dir` for `chord` metres,
/// spanning the logged arc lengths `arc0`…`arc1`.
#[derive(Clone, Copy, Debug)]
pub struct Coarse {
    /// Where the chord starts, m.
    pub start: Point,
    /// Its unit direction.
    pub dir: Point,
    /// Its length, m.
    pub chord: f64,
    /// The logged arc lengths at its ends, m.
    pub arc0: f64,
    pub arc1: f64,
    /// Logged arc length per metre of chord, `(arc1 - arc0) / chord`.
    pub arc_per_m: f64,
    /// Its box, `[min x, min y, max x, max y]`.
    pub bounds: [f64; 4],
}

/// The coarse path through `points` (arc lengths `arc`): a chord whenever the path has gone
/// [`COARSE_SEGMENT_M`] on, and one to the last point.
fn coarse_path(points: &[Point], arc: &[f64]) -> Vec<Coarse> {
    let mut out = Vec::new();
    let mut from = 0;
    for k in 1..points.len() {
        let last = k + 1 == points.len();
        let chord = points[from].distance(points[k]);
        if chord >= COARSE_SEGMENT_M || (last && chord > 1e-6) {
            let dir = (points[k] - points[from]) * (1.0 / chord);
            let (a, b) = (points[from], points[k]);
            let bounds = bounding_box([a, b].into_iter());
            let (arc0, arc1) = (arc[from], arc[k]);
            out.push(Coarse { start: a, dir, chord, arc0, arc1, arc_per_m: (arc1 - arc0) / chord, bounds });
            from = k;
        }
    }
    out
}

/// The moving tracks of `scene`: vehicles (and `other`) that move at least
/// [`PARKED_MAX_MOVE_M`] from where the log first has them, seen in two frames or more, in
/// track-id order.
pub fn moving_paths(scene: &Scene) -> Vec<LoggedPath> {
    // Sightings by the columns' dense track index (id order), so no map is needed.
    let columns = scene.agent_columns();
    let mut seen: Vec<Vec<(usize, u32)>> = vec![Vec::new(); columns.tracks()];
    for (t, f) in scene.frames.iter().enumerate() {
        let dense = scene.frame_columns(t).track;
        for (r, a) in f.agents.iter().enumerate() {
            if moving_kind(a.kind) {
                seen[dense[r] as usize].push((t, r as u32));
            }
        }
    }
    let row = |t: usize, r: u32| &scene.frames[t].agents[r as usize];
    let mut tracks = Vec::new();
    for (k, sightings) in seen.into_iter().enumerate() {
        if sightings.is_empty() {
            continue;
        }
        let id = columns.track_id(k as u32);
        let (first, r0) = sightings[0];
        let last = sightings.last().expect("a track has a sighting").0;
        let origin = row(first, r0).centroid;
        let moved = sightings.iter().any(|&(t, r)| row(t, r).centroid.distance(origin) >= PARKED_MAX_MOVE_M);
        if last == first || !moved {
            continue;
        }
        let span = last - first + 1;
        let mut rows = vec![None; span];
        for &(t, r) in &sightings {
            rows[t - first] = Some(r);
        }
        let mut points = Vec::with_capacity(span);
        let mut yaws = Vec::with_capacity(span);
        let mut before = (first, r0);
        for (k, cell) in rows.iter().enumerate() {
            let t = first + k;
            match cell {
                Some(r) => {
                    before = (t, *r);
                    points.push(row(t, *r).centroid);
                    yaws.push(row(t, *r).yaw_rad);
                }
                None => {
                    let after = sightings.iter().find(|s| s.0 > t).copied().expect("a gap ends in a sighting");
                    let (a, b) = (row(before.0, before.1).centroid, row(after.0, after.1).centroid);
                    let w = (t - before.0) as f64 / (after.0 - before.0) as f64;
                    points.push(a + (b - a) * w);
                    yaws.push(row(before.0, before.1).yaw_rad);
                }
            }
        }
        let mut arc = Vec::with_capacity(span);
        let mut s = 0.0;
        for (k, p) in points.iter().enumerate() {
            if k > 0 {
                s += points[k - 1].distance(*p);
            }
            arc.push(s);
        }
        let coarse = coarse_path(&points, &arc);
        if coarse.is_empty() {
            continue;
        }
        let coarse_boxes = RunBoxes::new(&coarse.iter().map(|c| c.bounds).collect::<Vec<_>>());
        tracks.push(LoggedPath {
            coarse,
            coarse_boxes,
            track_id: id,
            extent: row(first, r0).extent,
            first,
            rows,
            points,
            yaws,
            arc,
        });
    }
    tracks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_box_of_every_run_is_that_of_a_scan() {
        // Boxes of uneven sizes along a wandering line, 37 of them (not a power of two).
        let boxes: Vec<[f64; 4]> = (0..37)
            .map(|k| {
                let (x, y) = ((k as f64 * 1.7).sin() * 10.0, k as f64 * 0.9 - (k % 5) as f64);
                [x, y, x + 1.0 + (k % 3) as f64, y + 0.5 * (k % 4) as f64]
            })
            .collect();
        let table = RunBoxes::new(&boxes);
        for a in 0..=boxes.len() {
            for b in a..=boxes.len() {
                let scanned = (a < b).then(|| box_union(&boxes[a..b]));
                assert_eq!(table.of(a..b), scanned, "run {a}..{b}");
            }
        }
        assert_eq!(RunBoxes::new(&[]).of(0..0), None);
    }
}
