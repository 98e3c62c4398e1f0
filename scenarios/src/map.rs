//! The road map: lanes with centerlines, boundaries, topology and traffic control; crosswalks;
//! stop lines; and a uniform-grid spatial index for "what is near this point" queries.

use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::geometry::{
    bounding_box, point_in_polygon, point_polyline_distance, point_segment_distance, resample, wrap_angle, Point,
};

/// Index of a lane in [`Map::lanes`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct LaneId(pub u32);

/// What controls entry at a lane's end.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrafficControl {
    /// Nothing: the lane does not end at a controlled junction.
    None,
    /// A traffic light; its state per frame is in [`crate::Frame::traffic_lights`].
    Signal,
    /// A stop sign: come to a halt, then go when clear.
    Stop,
    /// A yield sign or a priority rule against this lane.
    Yield,
}

/// One lane: a directed centerline with its two boundaries and its neighbours in the lane graph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    /// The lane's id (its index in the map).
    pub id: LaneId,
    /// Identifier in the source (for real logs), empty for generated maps.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub source_id: String,
    /// Centerline in the direction of travel, m.
    pub centerline: Vec<Point>,
    /// Left boundary in the direction of travel.
    pub left_boundary: Vec<Point>,
    /// Right boundary in the direction of travel.
    pub right_boundary: Vec<Point>,
    /// Lanes that continue this one.
    pub successors: Vec<LaneId>,
    /// Lanes this one continues.
    pub predecessors: Vec<LaneId>,
    /// Parallel lanes to the left, same direction, that a lane change can reach.
    pub left_neighbours: Vec<LaneId>,
    /// Parallel lanes to the right, same direction.
    pub right_neighbours: Vec<LaneId>,
    /// Control at the lane's end.
    pub traffic_control: TrafficControl,
    /// Whether the lane lies inside a junction (a connector between roads).
    pub in_junction: bool,
    /// Posted speed limit, m/s, where known.
    pub speed_limit_mps: Option<f64>,
}

/// A pedestrian crossing, as a polygon.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Crosswalk {
    /// Outline, counter-clockwise or clockwise, not closed.
    pub polygon: Vec<Point>,
}

/// A stop line across the ends of the lanes it governs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StopLine {
    /// The line, from one side of the road to the other.
    pub line: Vec<Point>,
    /// Lanes that stop at it.
    pub lanes: Vec<LaneId>,
}

/// The serialised content of a [`Map`]: everything but the derived index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapData {
    /// Map identifier: scenes share a map when their map ids are equal.
    pub id: String,
    /// Lanes, indexed by [`LaneId`].
    pub lanes: Vec<Lane>,
    /// Crosswalks.
    pub crosswalks: Vec<Crosswalk>,
    /// Stop lines.
    pub stop_lines: Vec<StopLine>,
}

/// A road map with its spatial index. Build it with [`Map::new`]; it (de)serialises as [`MapData`].
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(from = "MapData", into = "MapData")]
pub struct Map {
    data: MapData,
    lane_index: GridIndex,
    crosswalk_index: GridIndex,
    /// Bounding box of each lane's centerline, `[min x, min y, max x, max y]`.
    lane_boxes: Vec<[f64; 4]>,
    /// Every centerline resampled to one point count (the first asked for), made on first use.
    lane_samples: OnceLock<(usize, Vec<Point>)>,
}

impl PartialEq for Map {
    fn eq(&self, other: &Self) -> bool {
        self.data == other.data
    }
}

impl From<MapData> for Map {
    fn from(data: MapData) -> Self {
        Map::new(data)
    }
}

impl From<Map> for MapData {
    fn from(map: Map) -> Self {
        map.data
    }
}

/// Cell size of the spatial index, m.
const CELL_M: f64 = 16.0;

impl Map {
    /// Builds the spatial index over `data`. Lane ids must equal lane positions.
    pub fn new(data: MapData) -> Self {
        let lane_index = GridIndex::build(data.lanes.iter().map(|l| l.centerline.as_slice()));
        let crosswalk_index = GridIndex::build(data.crosswalks.iter().map(|c| c.polygon.as_slice()));
        let lane_boxes = data.lanes.iter().map(|l| bounding_box(l.centerline.iter().copied())).collect();
        Map { data, lane_index, crosswalk_index, lane_boxes, lane_samples: OnceLock::new() }
    }
    /// Map identifier.
    pub fn id(&self) -> &str {
        &self.data.id
    }
    /// All lanes.
    pub fn lanes(&self) -> &[Lane] {
        &self.data.lanes
    }
    /// One lane.
    pub fn lane(&self, id: LaneId) -> &Lane {
        &self.data.lanes[id.0 as usize]
    }
    /// All crosswalks.
    pub fn crosswalks(&self) -> &[Crosswalk] {
        &self.data.crosswalks
    }
    /// All stop lines.
    pub fn stop_lines(&self) -> &[StopLine] {
        &self.data.stop_lines
    }
    /// The serialisable content.
    pub fn data(&self) -> &MapData {
        &self.data
    }

    /// The centerline of lane `id` resampled to `n` points evenly spaced by arc length
    /// ([`resample`]). The first `n` asked for is computed once for every lane of the map and
    /// kept (an observation asks for the same lanes at every frame); another `n` is computed on
    /// the spot. Both give the same points to the bit.
    pub fn resampled_centerline(&self, id: LaneId, n: usize) -> Cow<'_, [Point]> {
        let (kept_n, points) = self
            .lane_samples
            .get_or_init(|| (n, self.data.lanes.iter().flat_map(|l| resample(&l.centerline, n)).collect()));
        if *kept_n == n {
            let at = id.0 as usize * n;
            Cow::Borrowed(&points[at..at + n])
        } else {
            Cow::Owned(resample(&self.lane(id).centerline, n))
        }
    }

    /// Up to `k` lanes whose centerline comes within `radius_m` of `p`, nearest first, with
    /// their distances. Ties are broken by lane id, so the order is deterministic.
    pub fn nearest_lanes(&self, p: Point, radius_m: f64, k: usize) -> Vec<(LaneId, f64)> {
        // A lane whose bounding box is out of reach is out of reach (the slack keeps rounding
        // from dropping a lane the exact distance keeps).
        let reach = radius_m * (1.0 + 1e-9) + 1e-9;
        let in_reach = |i: &u32| {
            let b = &self.lane_boxes[*i as usize];
            let dx = (b[0] - p.x).max(p.x - b[2]).max(0.0);
            let dy = (b[1] - p.y).max(p.y - b[3]).max(0.0);
            !(dx > reach || dy > reach || dx * dx + dy * dy > reach * reach)
        };
        let mut found: Vec<(LaneId, f64)> = self
            .lane_index
            .candidates(p, radius_m)
            .into_iter()
            .filter(in_reach)
            .map(|i| (LaneId(i), point_polyline_distance(p, &self.data.lanes[i as usize].centerline)))
            .filter(|(_, d)| *d <= radius_m)
            .collect();
        found.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        found.truncate(k);
        found
    }

    /// Up to `k` crosswalks within `radius_m` of `p` (0 m when `p` is inside), nearest first.
    pub fn nearest_crosswalks(&self, p: Point, radius_m: f64, k: usize) -> Vec<(usize, f64)> {
        let mut found: Vec<(usize, f64)> = self
            .crosswalk_index
            .candidates(p, radius_m)
            .into_iter()
            .map(|i| {
                let poly = &self.data.crosswalks[i as usize].polygon;
                let d = if point_in_polygon(p, poly) {
                    0.0
                } else if poly.len() < 2 {
                    point_polyline_distance(p, poly)
                } else {
                    // The outline's edges, the closing one last.
                    let closing = point_segment_distance(p, poly[poly.len() - 1], poly[0]).0;
                    point_polyline_distance(p, poly).min(closing)
                };
                (i as usize, d)
            })
            .filter(|(_, d)| *d <= radius_m)
            .collect();
        found.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        found.truncate(k);
        found
    }

    /// The lane a vehicle at `p` heading `yaw_rad` is on: the nearest lane within `radius_m`
    /// whose direction at its nearest point is within 45° of the heading.
    pub fn aligned_lane(&self, p: Point, yaw_rad: f64, radius_m: f64) -> Option<LaneId> {
        self.nearest_lanes(p, radius_m, 8).into_iter().map(|(id, _)| id).find(|id| {
            let pts = &self.lane(*id).centerline;
            let (mut best, mut heading) = (f64::INFINITY, 0.0);
            for w in pts.windows(2) {
                let (d, _) = point_segment_distance(p, w[0], w[1]);
                if d < best {
                    best = d;
                    heading = (w[1] - w[0]).heading();
                }
            }
            wrap_angle(heading - yaw_rad).abs() < std::f64::consts::FRAC_PI_4
        })
    }

    /// The crosswalk that contains `p`, if any.
    pub fn crosswalk_containing(&self, p: Point) -> Option<usize> {
        self.crosswalk_index
            .candidates(p, 0.0)
            .into_iter()
            .map(|i| i as usize)
            .find(|&i| point_in_polygon(p, &self.data.crosswalks[i].polygon))
    }
}

/// Hashes a grid cell's two coordinates with one multiply each (the default SipHash costs more
/// than the lookup it serves, and cell keys need no protection from crafted collisions).
#[derive(Clone, Copy, Debug, Default)]
struct CellHasher(u64);

impl std::hash::Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(*b as u64);
        }
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

type CellMap = HashMap<(i64, i64), Vec<u32>, std::hash::BuildHasherDefault<CellHasher>>;

/// A uniform grid over the bounding boxes of polylines; each cell lists the items that touch it.
#[derive(Clone, Debug, Default)]
struct GridIndex {
    cells: CellMap,
    /// Items with a segment spanning more than [`MAX_SEGMENT_CELLS`] cells (a damaged or
    /// far-flung coordinate): every query considers them, so building stays cheap whatever the input.
    oversize: Vec<u32>,
}

/// Cells one segment may mark before its item goes to the always-checked list.
const MAX_SEGMENT_CELLS: i64 = 4096;

impl GridIndex {
    fn cell_of(v: f64) -> i64 {
        (v / CELL_M).floor() as i64
    }

    fn build<'a>(items: impl Iterator<Item = &'a [Point]>) -> Self {
        let mut cells = CellMap::default();
        let mut oversize = Vec::new();
        for (i, pts) in items.enumerate() {
            // Each segment is registered in the cells of its bounding box, so long straight
            // lanes do not fill every cell of their whole bounding box.
            let mut mark = |a: Point, b: Point| {
                let (x0, x1) = (Self::cell_of(a.x.min(b.x)), Self::cell_of(a.x.max(b.x)));
                let (y0, y1) = (Self::cell_of(a.y.min(b.y)), Self::cell_of(a.y.max(b.y)));
                let span =
                    (x1.saturating_sub(x0).saturating_add(1)).saturating_mul(y1.saturating_sub(y0).saturating_add(1));
                if span > MAX_SEGMENT_CELLS {
                    if oversize.last() != Some(&(i as u32)) {
                        oversize.push(i as u32);
                    }
                    return;
                }
                for cx in x0..=x1 {
                    for cy in y0..=y1 {
                        let list = cells.entry((cx, cy)).or_default();
                        if list.last() != Some(&(i as u32)) {
                            list.push(i as u32);
                        }
                    }
                }
            };
            match pts {
                [] => {}
                [only] => mark(*only, *only),
                _ => {
                    for w in pts.windows(2) {
                        mark(w[0], w[1]);
                    }
                    // A polygon's closing edge.
                    mark(pts[pts.len() - 1], pts[0]);
                }
            }
        }
        for list in cells.values_mut() {
            list.sort_unstable();
            list.dedup();
        }
        GridIndex { cells, oversize }
    }

    /// Items whose cells meet the square of half-side `radius` around `p`, sorted and unique.
    fn candidates(&self, p: Point, radius: f64) -> Vec<u32> {
        let mut out = self.oversize.clone();
        for cx in Self::cell_of(p.x - radius)..=Self::cell_of(p.x + radius) {
            for cy in Self::cell_of(p.y - radius)..=Self::cell_of(p.y + radius) {
                if let Some(list) = self.cells.get(&(cx, cy)) {
                    out.extend_from_slice(list);
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }
}

/// A bare lane along `pts` (boundaries on the centerline, no topology) for tests.
#[cfg(test)]
pub(crate) fn test_lane(id: u32, pts: Vec<Point>, traffic_control: TrafficControl, in_junction: bool) -> Lane {
    Lane {
        id: LaneId(id),
        source_id: String::new(),
        left_boundary: pts.clone(),
        right_boundary: pts.clone(),
        centerline: pts,
        successors: vec![],
        predecessors: vec![],
        left_neighbours: vec![],
        right_neighbours: vec![],
        traffic_control,
        in_junction,
        speed_limit_mps: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lane(id: u32, pts: Vec<Point>) -> Lane {
        test_lane(id, pts, TrafficControl::None, false)
    }

    #[test]
    fn nearest_lanes_matches_brute_force() {
        let mut lanes: Vec<Lane> = (0..40)
            .map(|i| {
                let y = i as f64 * 7.0 - 100.0;
                lane(i, vec![Point::new(-300.0, y), Point::new(-50.0, y + 20.0), Point::new(250.0, y - 5.0)])
            })
            .collect();
        // A lane with a segment thousands of cells long (as a damaged coordinate gives) is found
        // too, without marking every cell it crosses.
        lanes.push(lane(40, vec![Point::new(-1e9, 10.0), Point::new(1e9, -230.0)]));
        let map = Map::new(MapData { id: "t".into(), lanes, crosswalks: vec![], stop_lines: vec![] });
        for (px, py) in [(0.0, 0.0), (-280.0, 40.0), (240.0, -120.0), (100.0, 300.0)] {
            let p = Point::new(px, py);
            let got = map.nearest_lanes(p, 35.0, 30);
            let mut want: Vec<(LaneId, f64)> = map
                .lanes()
                .iter()
                .map(|l| (l.id, point_polyline_distance(p, &l.centerline)))
                .filter(|(_, d)| *d <= 35.0)
                .collect();
            want.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            want.truncate(30);
            assert_eq!(got, want, "query at {p:?}");
        }
    }

    #[test]
    fn kept_resampled_centerlines_and_crosswalk_distances_are_the_plain_ones() {
        let mut rng = crate::rng::Rng::new(2);
        let lanes: Vec<Lane> = (0..30)
            .map(|i| {
                let mut p = Point::new(rng.uniform(-100.0, 100.0), rng.uniform(-100.0, 100.0));
                let pts = (0..2 + rng.below(12))
                    .map(|_| {
                        p = p + Point::new(rng.uniform(-9.0, 9.0), rng.uniform(-9.0, 9.0));
                        p
                    })
                    .collect();
                lane(i, pts)
            })
            .collect();
        let crosswalks: Vec<Crosswalk> = (0..20)
            .map(|_| {
                let c = Point::new(rng.uniform(-100.0, 100.0), rng.uniform(-100.0, 100.0));
                let polygon = (0..1 + rng.below(6))
                    .map(|k| c + Point::from_heading(k as f64 * 1.1) * rng.uniform(1.0, 6.0))
                    .collect();
                Crosswalk { polygon }
            })
            .collect();
        let map = Map::new(MapData { id: "r".into(), lanes, crosswalks, stop_lines: vec![] });
        for n in [20, 7, 20] {
            for l in map.lanes() {
                assert_eq!(&*map.resampled_centerline(l.id, n), resample(&l.centerline, n).as_slice());
            }
        }
        for _ in 0..200 {
            let p = Point::new(rng.uniform(-120.0, 120.0), rng.uniform(-120.0, 120.0));
            let mut want: Vec<(usize, f64)> = map
                .crosswalks()
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let mut closed = c.polygon.clone();
                    closed.push(c.polygon[0]);
                    (i, if point_in_polygon(p, &c.polygon) { 0.0 } else { point_polyline_distance(p, &closed) })
                })
                .filter(|(_, d)| *d <= 35.0)
                .collect();
            want.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            want.truncate(20);
            assert_eq!(map.nearest_crosswalks(p, 35.0, 20), want, "query at {p:?}");
        }
    }

    #[test]
    fn map_round_trips_through_json_with_its_index() {
        let map = Map::new(MapData {
            id: "m".into(),
            lanes: vec![lane(0, vec![Point::new(0.0, 0.0), Point::new(50.0, 0.0)])],
            crosswalks: vec![Crosswalk {
                polygon: vec![
                    Point::new(10.0, -5.0),
                    Point::new(13.0, -5.0),
                    Point::new(13.0, 5.0),
                    Point::new(10.0, 5.0),
                ],
            }],
            stop_lines: vec![],
        });
        let back: Map = serde_json::from_str(&serde_json::to_string(&map).unwrap()).unwrap();
        assert_eq!(back, map);
        assert_eq!(back.crosswalk_containing(Point::new(11.0, 1.0)), Some(0));
        assert_eq!(back.nearest_crosswalks(Point::new(20.0, 0.0), 10.0, 5), vec![(0, 7.0)]);
        assert_eq!(back.nearest_lanes(Point::new(25.0, 3.0), 5.0, 5), vec![(LaneId(0), 3.0)]);
    }
}
