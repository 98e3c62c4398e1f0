//! The road map: lanes with centerlines, boundaries, topology and traffic control; crosswalks;
//! stop lines; and a box tree ([`crate::spatial`]) for "what is near this point" queries.

use std::borrow::Cow;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::geometry::{
    bounding_box, point_in_polygon, point_polyline_distance, point_polyline_distance_within, point_segment_distance,
    resample, rounding_reach, segment_runs, wrap_angle, Point,
};
use crate::spatial::{box_within, BoxTree};

/// Index of a lane in [`Map::lanes`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct LaneId(pub u32);

/// What controls entry at a lane's end.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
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
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MapData {
    /// Map identifier: scenes share a map when their map ids are equal.
    pub id: String,
    /// Lanes, indexed by [`LaneId`].
    pub lanes: Vec<Lane>,
    /// Crosswalks.
    pub crosswalks: Vec<Crosswalk>,
    /// Stop lines.
    pub stop_lines: Vec<StopLine>,
    /// Drivable surface beyond the lanes, as polygons (outline, not closed): generated road
    /// surfaces and junction boxes, Argoverse 2's `drivable_areas`. The drivable area is their
    /// union with the lanes' surfaces.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub drivable_areas: Vec<Vec<Point>>,
    /// Road edges with the road on their left (Waymo's `road_edge` convention): a point to the
    /// right of the edge nearest to it is off the road.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub road_edges: Vec<Vec<Point>>,
}

/// A road map with its spatial index. Build it with [`Map::new`]; it (de)serialises as [`MapData`].
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(from = "MapData", into = "MapData")]
pub struct Map {
    data: MapData,
    /// This map's number among the maps built in this process (a clone keeps it: same data,
    /// same answers): what a [`Neighbourhood`] checks that it belongs to.
    uid: u64,
    /// The lanes' centerline boxes.
    lane_index: BoxTree,
    /// The crosswalks' polygon boxes.
    crosswalk_index: BoxTree,
    /// Every centerline's [`segment_runs`], one lane after another.
    lane_runs: Vec<[f64; 4]>,
    /// Where each lane's runs start in `lane_runs` (one more entry than lanes).
    lane_run_starts: Vec<usize>,
    /// Every centerline resampled to one point count (the first asked for), made on first use.
    lane_samples: OnceLock<(usize, Vec<Point>)>,
    /// Every lane's surface polygon ([`Map::lane_surface`]), indexed for containment, made on
    /// first use.
    lane_surfaces: OnceLock<Vec<Option<BandedPolygon>>>,
    /// Every junction lane's conflicts and crossings ([`Map::junction_relations`]), made on
    /// first use.
    junction_relations: OnceLock<Vec<crate::right_of_way::JunctionRelations>>,
    /// The drivable-area polygons, indexed for containment, and their boxes.
    areas: Vec<BandedPolygon>,
    area_index: BoxTree,
    /// Every road-edge segment `(edge, segment)` and a box tree over them.
    edge_segments: Vec<(u32, u32)>,
    edge_index: BoxTree,
}

/// A polygon whose edges are sorted into bands across its longer side, so that a containment
/// test crosses only the edges of the point's band (a lane's surface has hundreds of edges, a
/// band a handful).
#[derive(Clone, Debug)]
struct BandedPolygon {
    points: Vec<Point>,
    /// `[min x, min y, max x, max y]`.
    bounds: [f64; 4],
    /// Bands are slices of x (else of y): the box's longer side.
    along_x: bool,
    /// Where band 0 starts and how wide a band is, m.
    start: f64,
    width: f64,
    /// The edges (edge `i` from point `i` to `i + 1`, the last back to 0) touching each band.
    bands: Vec<Vec<u32>>,
}

impl BandedPolygon {
    fn new(points: Vec<Point>) -> Self {
        let bounds = bounding_box(points.iter().copied());
        let along_x = bounds[2] - bounds[0] >= bounds[3] - bounds[1];
        let (start, end) = if along_x { (bounds[0], bounds[2]) } else { (bounds[1], bounds[3]) };
        let n = points.len();
        let count = (n / 2).clamp(1, 256);
        let width = ((end - start) / count as f64).max(1e-9);
        let mut polygon = BandedPolygon { points, bounds, along_x, start, width, bands: vec![Vec::new(); count] };
        for i in 0..n {
            let (a, b) = (polygon.along(polygon.points[i]), polygon.along(polygon.points[(i + 1) % n]));
            for k in polygon.band(a.min(b))..=polygon.band(a.max(b)) {
                polygon.bands[k].push(i as u32);
            }
        }
        polygon
    }

    /// The coordinate of `p` along the bands' axis.
    fn along(&self, p: Point) -> f64 {
        if self.along_x {
            p.x
        } else {
            p.y
        }
    }

    /// The band holding coordinate `u` along the axis (the first or last beyond either end).
    fn band(&self, u: f64) -> usize {
        (((u - self.start) / self.width).floor().max(0.0) as usize).min(self.bands.len() - 1)
    }

    /// Whether `p` is within `tolerance_m` of the outline: only the edges of the bands within
    /// `tolerance_m` of it can be.
    fn near_outline(&self, p: Point, tolerance_m: f64) -> bool {
        let b = self.bounds;
        let n = self.points.len();
        if n == 0
            || p.x < b[0] - tolerance_m
            || p.x > b[2] + tolerance_m
            || p.y < b[1] - tolerance_m
            || p.y > b[3] + tolerance_m
        {
            return false;
        }
        let u = self.along(p);
        (self.band(u - tolerance_m)..=self.band(u + tolerance_m)).any(|k| {
            self.bands[k].iter().any(|&i| {
                let i = i as usize;
                point_segment_distance(p, self.points[i], self.points[(i + 1) % n]).0 <= tolerance_m
            })
        })
    }

    /// Whether `p` is inside (the even-odd rule, with the ray cast across the bands).
    fn contains(&self, p: Point) -> bool {
        let b = self.bounds;
        if self.points.len() < 3 || p.x < b[0] || p.x > b[2] || p.y < b[1] || p.y > b[3] {
            return false;
        }
        // (u, v): u along the bands' axis, v across it.
        let uv = |q: Point| if self.along_x { (q.x, q.y) } else { (q.y, q.x) };
        let (pu, pv) = uv(p);
        let n = self.points.len();
        let mut inside = false;
        for &i in &self.bands[self.band(pu)] {
            let (a, c) = (uv(self.points[i as usize]), uv(self.points[(i as usize + 1) % n]));
            if (a.0 > pu) != (c.0 > pu) && pv < (c.1 - a.1) * (pu - a.0) / (c.0 - a.0) + a.1 {
                inside = !inside;
            }
        }
        inside
    }
}

/// How far a road edge has a say on whether a point is on the road, m: farther from every edge
/// (beyond the map's edges, across a wide junction) only the lanes and areas decide.
pub const ROAD_EDGE_REACH_M: f64 = 10.0;

/// Half the width given to a lane whose source has no boundaries, m.
pub const LANE_HALF_WIDTH_M: f64 = 1.75;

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

impl Map {
    /// Builds the spatial index over `data`. Lane ids must equal lane positions.
    pub fn new(data: MapData) -> Self {
        let lane_boxes: Vec<[f64; 4]> = data.lanes.iter().map(|l| bounding_box(l.centerline.iter().copied())).collect();
        let crosswalk_boxes: Vec<[f64; 4]> =
            data.crosswalks.iter().map(|c| bounding_box(c.polygon.iter().copied())).collect();
        let mut lane_runs = Vec::new();
        let mut lane_run_starts = vec![0];
        for l in &data.lanes {
            lane_runs.extend(segment_runs(&l.centerline));
            lane_run_starts.push(lane_runs.len());
        }
        let areas: Vec<BandedPolygon> = data.drivable_areas.iter().map(|a| BandedPolygon::new(a.clone())).collect();
        let area_boxes: Vec<[f64; 4]> = areas.iter().map(|a| a.bounds).collect();
        let mut edge_segments = Vec::new();
        let mut edge_boxes = Vec::new();
        for (e, line) in data.road_edges.iter().enumerate() {
            for k in 0..line.len().saturating_sub(1) {
                edge_segments.push((e as u32, k as u32));
                edge_boxes.push(bounding_box([line[k], line[k + 1]].into_iter()));
            }
        }
        // Numbers only tell maps apart, so the order threads draw them in changes nothing.
        static NEXT_UID: AtomicU64 = AtomicU64::new(1);
        Map {
            areas,
            area_index: BoxTree::new(&area_boxes),
            edge_segments,
            edge_index: BoxTree::new(&edge_boxes),
            data,
            uid: NEXT_UID.fetch_add(1, Ordering::Relaxed),
            lane_index: BoxTree::new(&lane_boxes),
            crosswalk_index: BoxTree::new(&crosswalk_boxes),
            lane_runs,
            lane_run_starts,
            lane_samples: OnceLock::new(),
            lane_surfaces: OnceLock::new(),
            junction_relations: OnceLock::new(),
        }
    }

    /// The surface of lane `id`: its left boundary, then its right boundary backwards; `None`
    /// where the source gives no boundaries (the lane is then [`LANE_HALF_WIDTH_M`] either side
    /// of its centerline).
    pub fn lane_surface(&self, id: LaneId) -> Option<&[Point]> {
        self.surface(id).map(|s| s.points.as_slice())
    }

    fn surface(&self, id: LaneId) -> Option<&BandedPolygon> {
        let all = self.lane_surfaces.get_or_init(|| {
            self.data
                .lanes
                .iter()
                .map(|l| {
                    (l.left_boundary.len() >= 2 && l.right_boundary.len() >= 2).then(|| {
                        BandedPolygon::new(
                            l.left_boundary.iter().chain(l.right_boundary.iter().rev()).copied().collect(),
                        )
                    })
                })
                .collect()
        });
        all[id.0 as usize].as_ref()
    }

    /// Whether `p` is on lane `id` (inside its surface) or within `tolerance_m` of it.
    pub fn on_lane(&self, id: LaneId, p: Point, tolerance_m: f64) -> bool {
        self.inside_lane(id, p) || self.near_lane(id, p, tolerance_m)
    }

    fn inside_lane(&self, id: LaneId, p: Point) -> bool {
        match self.surface(id) {
            Some(surface) => surface.contains(p),
            None => crate::geometry::point_polyline_distance(p, &self.lane(id).centerline) <= LANE_HALF_WIDTH_M,
        }
    }

    /// Whether `p` is within `tolerance_m` of lane `id`'s surface outline.
    fn near_lane(&self, id: LaneId, p: Point, tolerance_m: f64) -> bool {
        match self.surface(id) {
            Some(surface) => surface.near_outline(p, tolerance_m),
            None => {
                crate::geometry::point_polyline_distance(p, &self.lane(id).centerline) - LANE_HALF_WIDTH_M
                    <= tolerance_m
            }
        }
    }

    /// Whether every point of `points` (the corners of a box, say) lies on the drivable area or
    /// within `tolerance_m` of it: nuPlan's drivable-area test of the corners of the ego box. The
    /// drivable area is the union of the lanes' surfaces (junction lanes included, the road
    /// surface every source has), the map's drivable-area polygons ([`MapData::drivable_areas`])
    /// and, within [`ROAD_EDGE_REACH_M`] of a road edge, the road side of the edges
    /// ([`Map::road_edge_side`]). The lanes near the points are gathered once (a lane's surface
    /// reaches at most a few metres beyond its centerline's box), and the lane that held the
    /// previous point is tried first.
    pub fn all_on_drivable_area(&self, points: &[Point], tolerance_m: f64) -> bool {
        self.all_on_drivable_area_from(points, tolerance_m, &mut DrivableHint::default())
    }

    /// [`Map::all_on_drivable_area`] along a trajectory, with what `hint` carries from the
    /// frame before ([`DrivableHint`]): the lane that held the first point is tried first (the
    /// ego is mostly on the lane it was on a frame before, and all its corners on one lane need
    /// no other lane), and the lanes and areas near the points are taken from its Verlet list
    /// instead of a walk down the box trees. The answer is the same whatever the hint.
    pub fn all_on_drivable_area_from(&self, points: &[Point], tolerance_m: f64, hint: &mut DrivableHint) -> bool {
        let Some(first) = points.first() else { return true };
        // The lane is one of this map's where the list was gathered on it.
        if let Some(id) = hint.lane.filter(|_| hint.map == self.uid) {
            if points.iter().all(|&p| self.inside_lane(id, p)) {
                return true;
            }
        }
        let spread = points.iter().map(|p| p.distance(*first)).fold(0.0, f64::max);
        let (lane_reach, area_reach) = (8.0 + tolerance_m + spread, tolerance_m + spread);
        self.gather_drivable(hint, *first, lane_reach, area_reach);
        let DrivableHint { lane: hint_lane, lanes, areas: area_boxes, near, near_areas, .. } = hint;
        // The candidates within reach of this point, in the trees' order: exactly what a walk
        // down the trees from here finds (`box_within` with the same reach).
        near.clear();
        near.extend(lanes.iter().filter(|(_, b)| box_within(b, *first, lane_reach)).map(|(i, _)| LaneId(*i)));
        near_areas.clear();
        near_areas.extend(area_boxes.iter().filter(|(_, b)| box_within(b, *first, area_reach)).map(|(i, _)| *i));
        debug_assert_eq!(*near, {
            let mut walked = Vec::new();
            self.lane_index.for_each_within(*first, lane_reach, |i, _| walked.push(LaneId(i)));
            walked
        });
        debug_assert_eq!(*near_areas, {
            let mut walked = Vec::new();
            self.area_index.for_each_within(*first, area_reach, |i, _| walked.push(i));
            walked
        });
        let (near, areas) = (&*near, &*near_areas);
        let mut last = 0;
        let mut first_lane = None;
        let on = points.iter().all(|&p| {
            if near.get(last).is_some_and(|&id| self.inside_lane(id, p)) {
                first_lane.get_or_insert(near[last]);
                return true;
            }
            if let Some(k) = near.iter().position(|&id| self.inside_lane(id, p)) {
                last = k;
                first_lane.get_or_insert(near[k]);
                return true;
            }
            areas.iter().any(|&i| self.areas[i as usize].contains(p))
                || self.road_edge_side(p).is_some_and(|d| d <= tolerance_m)
                || near.iter().any(|&id| self.near_lane(id, p, tolerance_m))
                || areas.iter().any(|&i| self.areas[i as usize].near_outline(p, tolerance_m))
        });
        if first_lane.is_some() {
            *hint_lane = first_lane;
        }
        on
    }

    /// Makes `hint`'s Verlet list cover queries of `lane_reach` and `area_reach` from `p`: kept
    /// where it was gathered for the same map and reaches within [`NEIGHBOURHOOD_REUSE_M`] of
    /// `p`, else gathered again from `p` with [`NEIGHBOURHOOD_MARGIN_M`] more reach. A box
    /// within reach r of p is within r + |p − c| of the centre c (the triangle inequality); the
    /// metre between the margin and the reuse distance is far more than rounding moves a gap.
    fn gather_drivable(&self, hint: &mut DrivableHint, p: Point, lane_reach: f64, area_reach: f64) {
        if hint.lane_reach == lane_reach && hint.area_reach == area_reach && self.reuses(hint.map, hint.centre, p) {
            return;
        }
        if hint.map != self.uid {
            hint.lane = None;
        }
        (hint.map, hint.centre, hint.lane_reach, hint.area_reach) = (self.uid, p, lane_reach, area_reach);
        let (lanes, areas) = (&mut hint.lanes, &mut hint.areas);
        lanes.clear();
        areas.clear();
        self.lane_index.for_each_within(p, lane_reach + NEIGHBOURHOOD_MARGIN_M, |i, b| lanes.push((i, *b)));
        self.area_index.for_each_within(p, area_reach + NEIGHBOURHOOD_MARGIN_M, |i, b| areas.push((i, *b)));
    }

    /// The signed distance of `p` to the nearest road edge within [`ROAD_EDGE_REACH_M`] (negative
    /// on the road side, the edge's left; positive off it), `None` with no edge that near. Where
    /// the nearest point is a vertex, the two segments meeting there decide together: at a
    /// convex corner of the road the point is off if it is right of either, at a concave one if
    /// right of both (the pseudo-normal rule of Waymo's sim-agents off-road metric).
    pub fn road_edge_side(&self, p: Point) -> Option<f64> {
        let mut best: Option<(f64, u32, u32, f64)> = None;
        self.edge_index.for_each_within(p, ROAD_EDGE_REACH_M, |i, _| {
            let (e, k) = self.edge_segments[i as usize];
            let line = &self.data.road_edges[e as usize];
            let (d, t) = point_segment_distance(p, line[k as usize], line[k as usize + 1]);
            if d <= ROAD_EDGE_REACH_M && best.is_none_or(|b| d < b.0 || (d == b.0 && (e, k) < (b.1, b.2))) {
                best = Some((d, e, k, t));
            }
        });
        let (d, e, k, t) = best?;
        let line = &self.data.road_edges[e as usize];
        let (k, n) = (k as usize, line.len());
        let cyclic = n > 3 && line[0].distance(line[n - 1]) < 1.0;
        let side = |j: usize| (line[j + 1] - line[j]).cross(p - line[j]) < 0.0;
        let turn = |a: usize, b: usize| (line[a + 1] - line[a]).cross(line[b + 1] - line[b]) > 0.0;
        let neighbour = |j: usize, before: bool| -> Option<usize> {
            if before {
                if j > 0 {
                    Some(j - 1)
                } else {
                    cyclic.then_some(n - 2)
                }
            } else if j + 2 < n {
                Some(j + 1)
            } else {
                cyclic.then_some(0)
            }
        };
        let off = match (t <= 0.0, t >= 1.0) {
            (true, _) => match neighbour(k, true) {
                Some(j) if turn(j, k) => side(j) || side(k),
                Some(j) => side(j) && side(k),
                None => side(k),
            },
            (_, true) => match neighbour(k, false) {
                Some(j) if turn(k, j) => side(k) || side(j),
                Some(j) => side(k) && side(j),
                None => side(k),
            },
            _ => side(k),
        };
        Some(if off { d } else { -d })
    }

    /// The drivable-area polygons beyond the lanes ([`MapData::drivable_areas`]).
    pub fn drivable_areas(&self) -> &[Vec<Point>] {
        &self.data.drivable_areas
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
    /// their distances ([`point_polyline_distance`]). Ties are broken by lane id, so the order
    /// is deterministic.
    pub fn nearest_lanes(&self, p: Point, radius_m: f64, k: usize) -> Vec<(LaneId, f64)> {
        // A lane whose box is out of reach is out of reach (the slack keeps rounding from
        // dropping a lane the exact distance keeps); the others are measured run by run.
        let mut found = Vec::new();
        self.lane_index
            .for_each_within(p, rounding_reach(radius_m), |i, _| self.measure_lane(i, p, radius_m, &mut found));
        nearest_first(found, k)
    }

    /// [`Map::nearest_lanes`], from the candidates of `near` (gathered again first where they
    /// do not cover `p`): the same answer to the bit, without a walk down the box tree while
    /// `p` stays near the neighbourhood's centre. The answer is held by `near` (until its next
    /// lane query), so a query frame after frame allocates nothing.
    pub fn nearest_lanes_near<'n>(
        &self,
        near: &'n mut Neighbourhood,
        p: Point,
        radius_m: f64,
        k: usize,
    ) -> &'n [(LaneId, f64)] {
        self.gather(near, p, radius_m);
        let found = &mut near.found_lanes;
        found.clear();
        for_each_candidate(&near.lanes, p, radius_m, |i| self.measure_lane(i, p, radius_m, found));
        nearest_first_in(found, k);
        found
    }

    /// Adds lane `i` and its distance from `p` to `found` where it is within `radius_m`.
    fn measure_lane(&self, i: u32, p: Point, radius_m: f64, found: &mut Vec<(LaneId, f64)>) {
        let i = i as usize;
        let runs = &self.lane_runs[self.lane_run_starts[i]..self.lane_run_starts[i + 1]];
        if let Some(d) = point_polyline_distance_within(p, &self.data.lanes[i].centerline, runs, radius_m) {
            found.push((LaneId(i as u32), d));
        }
    }

    /// Up to `k` crosswalks within `radius_m` of `p` (0 m when `p` is inside), nearest first.
    pub fn nearest_crosswalks(&self, p: Point, radius_m: f64, k: usize) -> Vec<(usize, f64)> {
        let mut found = Vec::new();
        self.crosswalk_index
            .for_each_within(p, rounding_reach(radius_m), |i, _| self.measure_crosswalk(i, p, radius_m, &mut found));
        nearest_first(found, k)
    }

    /// [`Map::nearest_crosswalks`] from the candidates of `near`, as [`Map::nearest_lanes_near`].
    pub fn nearest_crosswalks_near<'n>(
        &self,
        near: &'n mut Neighbourhood,
        p: Point,
        radius_m: f64,
        k: usize,
    ) -> &'n [(usize, f64)] {
        self.gather(near, p, radius_m);
        let found = &mut near.found_crosswalks;
        found.clear();
        for_each_candidate(&near.crosswalks, p, radius_m, |i| self.measure_crosswalk(i, p, radius_m, found));
        nearest_first_in(found, k);
        found
    }

    /// Adds crosswalk `i` and its distance from `p` to `found` where it is within `radius_m`.
    fn measure_crosswalk(&self, i: u32, p: Point, radius_m: f64, found: &mut Vec<(usize, f64)>) {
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
        if d <= radius_m {
            found.push((i as usize, d));
        }
    }

    /// Whether a Verlet list gathered on the map numbered `map` around `centre` serves a query
    /// from `p`: this map's, and `p` within [`NEIGHBOURHOOD_REUSE_M`] of the centre (NaN anywhere
    /// fails a comparison, so it is gathered again).
    fn reuses(&self, map: u64, centre: Point, p: Point) -> bool {
        let (dx, dy) = (p.x - centre.x, p.y - centre.y);
        map == self.uid && dx * dx + dy * dy <= NEIGHBOURHOOD_REUSE_M * NEIGHBOURHOOD_REUSE_M
    }

    /// Makes `near` hold every lane and crosswalk whose box the tree would find within
    /// `rounding_reach(radius_m)` of `p`, unless it already does: it belongs to this map, was
    /// gathered for `radius_m`, and `p` is within [`NEIGHBOURHOOD_REUSE_M`] of its centre.
    fn gather(&self, near: &mut Neighbourhood, p: Point, radius_m: f64) {
        if near.radius_m == radius_m && self.reuses(near.map, near.centre, p) {
            return;
        }
        // A box within reach r of p is within r + |p − c| of the centre c (the triangle
        // inequality); the metre between the gathering margin and the reuse distance is far
        // more than rounding moves a gap at any real coordinate.
        let reach = rounding_reach(radius_m) + NEIGHBOURHOOD_MARGIN_M;
        (near.map, near.centre, near.radius_m) = (self.uid, p, radius_m);
        let (lanes, crosswalks) = (&mut near.lanes, &mut near.crosswalks);
        lanes.clear();
        crosswalks.clear();
        self.lane_index.for_each_within(p, reach, |i, b| lanes.push((i, *b)));
        self.crosswalk_index.for_each_within(p, reach, |i, b| crosswalks.push((i, *b)));
    }

    /// The lane a vehicle at `p` heading `yaw_rad` is on: the nearest lane within `radius_m`
    /// whose direction at its nearest point is within 45° of the heading.
    pub fn aligned_lane(&self, p: Point, yaw_rad: f64, radius_m: f64) -> Option<LaneId> {
        self.nearest_lanes(p, radius_m, 8).into_iter().map(|(id, _)| id).find(|id| {
            wrap_angle(self.nearest_on_lane(*id, p).heading_rad - yaw_rad).abs() < std::f64::consts::FRAC_PI_4
        })
    }

    /// Where `p` falls on lane `id`: the nearest point of its centerline (the first nearest
    /// segment where several are as near), the direction there, and how far from the lane's end.
    pub fn nearest_on_lane(&self, id: LaneId, p: Point) -> LanePoint {
        let pts = &self.lane(id).centerline;
        let mut best = LanePoint { distance_m: f64::INFINITY, heading_rad: 0.0, to_end_m: 0.0 };
        let (mut along, mut best_along) = (0.0, 0.0);
        for w in pts.windows(2) {
            let len = w[0].distance(w[1]);
            let (d, t) = point_segment_distance(p, w[0], w[1]);
            if d < best.distance_m {
                best.distance_m = d;
                best.heading_rad = (w[1] - w[0]).heading();
                best_along = along + t * len;
            }
            along += len;
        }
        best.to_end_m = along - best_along;
        best
    }

    /// What junction lane `id` gives way to: the junction lanes of other approaches it
    /// conflicts with and the crosswalks it crosses ([`crate::right_of_way`]; empty for a lane
    /// outside a junction). Worked out for the whole map on first use.
    pub fn junction_relations(&self, id: LaneId) -> &crate::right_of_way::JunctionRelations {
        &self.junction_relations.get_or_init(|| crate::right_of_way::relations(&self.data))[id.0 as usize]
    }

    /// The crosswalk that contains `p`, if any (the first in map order where several do).
    pub fn crosswalk_containing(&self, p: Point) -> Option<usize> {
        let mut first: Option<usize> = None;
        self.crosswalk_index.for_each_within(p, rounding_reach(0.0), |i, _| {
            let i = i as usize;
            if first.is_none_or(|f| i < f) && point_in_polygon(p, &self.data.crosswalks[i].polygon) {
                first = Some(i);
            }
        });
        first
    }
}

/// Calls `visit` with each of a neighbourhood's `candidates` whose box the box tree would find
/// within `radius_m` of `p` (the same test, `rounding_reach` of the radius).
fn for_each_candidate(candidates: &[(u32, [f64; 4])], p: Point, radius_m: f64, mut visit: impl FnMut(u32)) {
    let reach = rounding_reach(radius_m);
    for (i, b) in candidates {
        if box_within(b, p, reach) {
            visit(*i);
        }
    }
}

/// Sorts `found` nearest first, ties by index, and keeps the first `k`.
fn nearest_first<I: Ord>(mut found: Vec<(I, f64)>, k: usize) -> Vec<(I, f64)> {
    nearest_first_in(&mut found, k);
    found
}

/// [`nearest_first`] in place.
fn nearest_first_in<I: Ord>(found: &mut Vec<(I, f64)>, k: usize) {
    found.sort_unstable_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    found.truncate(k);
}

/// How far around its centre a [`Neighbourhood`] gathers beyond the query radius, m.
pub const NEIGHBOURHOOD_MARGIN_M: f64 = 5.0;
/// How far from its centre a [`Neighbourhood`] answers queries before it is gathered again, m:
/// about half a second of driving at urban speeds. A metre less than the margin.
pub const NEIGHBOURHOOD_REUSE_M: f64 = NEIGHBOURHOOD_MARGIN_M - 1.0;

/// The lanes and crosswalks of one map whose boxes come within a query radius plus
/// [`NEIGHBOURHOOD_MARGIN_M`] of a centre: every element a query of that radius can find from a
/// point within [`NEIGHBOURHOOD_REUSE_M`] of the centre (a Verlet list).
///
/// A caller that asks from nearly the same place frame after frame (the ego at 10 Hz) keeps one
/// and passes it to [`Map::nearest_lanes_near`] and [`Map::nearest_crosswalks_near`]; they walk
/// the box tree again only when the point has moved beyond the reuse distance, or the map or
/// the radius is another. Their answers are those of [`Map::nearest_lanes`] and
/// [`Map::nearest_crosswalks`], to the bit.
#[derive(Clone, Debug, Default)]
pub struct Neighbourhood {
    /// The map's `uid`; 0, which no map has, before the first gathering.
    map: u64,
    /// Where it was gathered.
    centre: Point,
    /// The query radius it was gathered for, m.
    radius_m: f64,
    /// Candidate lanes with their centerline boxes.
    lanes: Vec<(u32, [f64; 4])>,
    /// Candidate crosswalks with their polygon boxes.
    crosswalks: Vec<(u32, [f64; 4])>,
    /// The last answer of [`Map::nearest_lanes_near`], kept for its memory.
    found_lanes: Vec<(LaneId, f64)>,
    /// The last answer of [`Map::nearest_crosswalks_near`], kept for its memory.
    found_crosswalks: Vec<(usize, f64)>,
}

/// What [`Map::all_on_drivable_area_from`] carries from one frame of a trajectory to the next:
/// the lane that held the last first point, and the lanes and drivable areas whose boxes come
/// within the last query's reaches plus [`NEIGHBOURHOOD_MARGIN_M`] of where they were gathered
/// (a Verlet list, as [`Neighbourhood`]). What it holds changes no answer, only how fast one is
/// found; a fresh one (`default`) knows nothing.
#[derive(Clone, Debug, Default)]
pub struct DrivableHint {
    /// The lane that held the first point of the last query that found one.
    lane: Option<LaneId>,
    /// The map's `uid`; 0, which no map has, before the first gathering.
    map: u64,
    /// Where the candidates were gathered.
    centre: Point,
    /// The lane and area reaches they were gathered for, m.
    lane_reach: f64,
    area_reach: f64,
    /// Candidate lanes and areas with their boxes, in their trees' order.
    lanes: Vec<(u32, [f64; 4])>,
    areas: Vec<(u32, [f64; 4])>,
    /// Scratch: the candidates within reach of the current query.
    near: Vec<LaneId>,
    near_areas: Vec<u32>,
}

/// Where a point falls on a lane ([`Map::nearest_on_lane`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LanePoint {
    /// Distance to the centerline, m.
    pub distance_m: f64,
    /// Direction of the centerline at its nearest point, rad.
    pub heading_rad: f64,
    /// Length of centerline from that point to the lane's end, m.
    pub to_end_m: f64,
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
        let map = Map::new(MapData { id: "t".into(), lanes, crosswalks: vec![], ..Default::default() });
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
        // Random walks of up to 60 points (several runs each, repeated vertices), some lanes
        // empty or a single point, queried anywhere around them.
        let mut rng = crate::rng::Rng::new(21);
        let lanes: Vec<Lane> = (0..150)
            .map(|i| {
                let mut q = Point::new(rng.uniform(-300.0, 300.0), rng.uniform(-300.0, 300.0));
                let pts = (0..rng.below(60))
                    .map(|_| {
                        if !rng.chance(0.1) {
                            q = q + Point::new(rng.uniform(-3.0, 3.0), rng.uniform(-3.0, 3.0));
                        }
                        q
                    })
                    .collect();
                lane(i, pts)
            })
            .collect();
        let map = Map::new(MapData { id: "w".into(), lanes, crosswalks: vec![], ..Default::default() });
        for _ in 0..300 {
            let p = Point::new(rng.uniform(-350.0, 350.0), rng.uniform(-350.0, 350.0));
            let (radius, k) = ([35.0, rng.uniform(0.0, 80.0)][rng.below(2)], 1 + rng.below(40));
            let mut want: Vec<(LaneId, f64)> = map
                .lanes()
                .iter()
                .map(|l| (l.id, point_polyline_distance(p, &l.centerline)))
                .filter(|(_, d)| *d <= radius)
                .collect();
            want.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            want.truncate(k);
            assert_eq!(map.nearest_lanes(p, radius, k), want, "query at {p:?} within {radius}");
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
        let map = Map::new(MapData { id: "r".into(), lanes, crosswalks, ..Default::default() });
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
            let inside = map.crosswalks().iter().position(|c| point_in_polygon(p, &c.polygon));
            assert_eq!(map.crosswalk_containing(p), inside, "query at {p:?}");
        }
    }

    #[test]
    fn neighbourhood_answers_are_the_tree_answers() {
        // Two maps of random-walk lanes and small crosswalks, one of them a million metres
        // out; a point that walks (mostly under a metre a step, sometimes a jump), asks with
        // one neighbourhood per map and switches radius and map now and then.
        let mut rng = crate::rng::Rng::new(33);
        let maps: Vec<Map> = [0.0, 1e6]
            .into_iter()
            .map(|offset| {
                let lanes: Vec<Lane> = (0..120)
                    .map(|i| {
                        let mut q = Point::new(offset + rng.uniform(-200.0, 200.0), rng.uniform(-200.0, 200.0));
                        let pts = (0..rng.below(40))
                            .map(|_| {
                                q = q + Point::new(rng.uniform(-4.0, 4.0), rng.uniform(-4.0, 4.0));
                                q
                            })
                            .collect();
                        lane(i, pts)
                    })
                    .collect();
                let crosswalks = (0..40)
                    .map(|_| {
                        let c = Point::new(offset + rng.uniform(-200.0, 200.0), rng.uniform(-200.0, 200.0));
                        let polygon = (0..rng.below(6))
                            .map(|k| c + Point::from_heading(k as f64) * rng.uniform(1.0, 5.0))
                            .collect();
                        Crosswalk { polygon }
                    })
                    .collect();
                Map::new(MapData { id: "n".into(), lanes, crosswalks, ..Default::default() })
            })
            .collect();
        let mut shared = Neighbourhood::default();
        let mut own = [Neighbourhood::default(), Neighbourhood::default()];
        let (mut p, mut m, mut radius) = (Point::new(0.0, 0.0), 0, 35.0);
        for step in 0..3000 {
            if rng.chance(0.01) {
                m = 1 - m;
                p = Point::new(p.x + if m == 1 { 1e6 } else { -1e6 }, p.y);
            }
            if rng.chance(0.02) {
                radius = [35.0, rng.uniform(0.0, 60.0)][rng.below(2)];
            }
            let jump = if rng.chance(0.02) { 150.0 } else { 1.0 };
            p = p + Point::new(rng.uniform(-jump, jump), rng.uniform(-jump, jump));
            let map = &maps[m];
            let lanes = map.nearest_lanes(p, radius, 30);
            let crosswalks = map.nearest_crosswalks(p, radius, 20);
            for near in [&mut own[m], &mut shared] {
                assert_eq!(map.nearest_lanes_near(near, p, radius, 30), lanes, "step {step}: lanes at {p:?}");
                assert_eq!(map.nearest_crosswalks_near(near, p, radius, 20), crosswalks, "step {step} at {p:?}");
            }
        }
        // A point that is not a number finds nothing, by either path.
        let nan = Point::new(f64::NAN, 0.0);
        assert!(maps[0].nearest_lanes_near(&mut shared, nan, 35.0, 30).is_empty());
        assert!(maps[0].nearest_lanes(nan, 35.0, 30).is_empty());
    }

    #[test]
    fn banded_containment_and_outline_distance_are_the_plain_ones() {
        let mut rng = crate::rng::Rng::new(11);
        for case in 0..200 {
            // A lane-like strip along a wandering centerline, at any heading, and a few blobs.
            let n = 2 + rng.below(60);
            let mut c = Point::new(rng.uniform(-50.0, 50.0), rng.uniform(-50.0, 50.0));
            let mut heading = rng.uniform(-3.2, 3.2);
            let half = rng.uniform(0.5, 3.0);
            let (mut left, mut right) = (Vec::new(), Vec::new());
            for _ in 0..n {
                let side = Point::from_heading(heading).perp_left() * half;
                left.push(c + side);
                right.push(c - side);
                heading += rng.uniform(-0.2, 0.2);
                c = c + Point::from_heading(heading) * rng.uniform(0.2, 4.0);
            }
            let poly: Vec<Point> = if case % 5 == 0 {
                (0..3 + rng.below(12)).map(|_| Point::new(rng.uniform(-9.0, 9.0), rng.uniform(-9.0, 9.0))).collect()
            } else {
                left.into_iter().chain(right.into_iter().rev()).collect()
            };
            let banded = BandedPolygon::new(poly.clone());
            let b = banded.bounds;
            for _ in 0..300 {
                let p = Point::new(rng.uniform(b[0] - 2.0, b[2] + 2.0), rng.uniform(b[1] - 2.0, b[3] + 2.0));
                assert_eq!(banded.contains(p), point_in_polygon(p, &poly), "case {case} at {p:?}");
                let gap = (0..poly.len())
                    .map(|i| point_segment_distance(p, poly[i], poly[(i + 1) % poly.len()]).0)
                    .fold(f64::INFINITY, f64::min);
                for tolerance in [0.0, 0.3, 1.0] {
                    assert_eq!(banded.near_outline(p, tolerance), gap <= tolerance, "case {case} at {p:?}");
                }
            }
        }
    }

    #[test]
    fn road_edges_and_areas_extend_the_drivable_area() {
        // A square block of road 0..20 × 0..20 drawn counter-clockwise (road on the left), and
        // a drivable area beside it; no lanes reach either.
        let square = vec![
            Point::new(0.0, 0.0),
            Point::new(20.0, 0.0),
            Point::new(20.0, 20.0),
            Point::new(0.0, 20.0),
            Point::new(0.0, 0.0),
        ];
        let area = vec![Point::new(40.0, 0.0), Point::new(50.0, 0.0), Point::new(50.0, 10.0), Point::new(40.0, 10.0)];
        let far =
            vec![test_lane(0, vec![Point::new(0.0, 500.0), Point::new(10.0, 500.0)], TrafficControl::None, false)];
        let map = Map::new(MapData {
            id: "e".into(),
            lanes: far,
            drivable_areas: vec![area],
            road_edges: vec![square],
            ..Default::default()
        });
        let side = |x: f64, y: f64| map.road_edge_side(Point::new(x, y));
        assert!((side(10.0, 1.0).unwrap() + 1.0).abs() < 1e-12, "1 m inside the bottom edge");
        assert!((side(10.0, -2.0).unwrap() - 2.0).abs() < 1e-12, "2 m below it: off");
        assert!(side(21.0, 21.0).unwrap() > 0.0, "beyond a convex corner: off");
        assert!(side(19.0, 19.5).unwrap() < 0.0, "inside the corner");
        assert!(side(10.0, 35.0).is_none(), "out of every edge's reach");
        let on = |x: f64, y: f64| map.all_on_drivable_area(&[Point::new(x, y)], 0.3);
        assert!(on(10.0, 10.0) && on(10.0, -0.2) && !on(10.0, -0.5), "the block, with the tolerance");
        assert!(on(45.0, 5.0) && on(50.2, 5.0) && !on(51.0, 5.0), "the area, with the tolerance");
    }

    #[test]
    fn a_carried_drivable_hint_gives_the_answers_of_a_fresh_one() {
        // Crossing strips of road 3.5 m wide and a drivable area, and boxes walked over and off
        // them with one hint carried from step to step (and from one map to the other).
        let strip = |id: u32, a: Point, b: Point| {
            let side = (b - a).perp_left() * (1.75 / a.distance(b));
            let mut l = test_lane(id, vec![a, b], TrafficControl::None, false);
            (l.left_boundary, l.right_boundary) = (vec![a + side, b + side], vec![a - side, b - side]);
            l
        };
        let lanes: Vec<Lane> = (0..12)
            .map(|i| {
                let k = i as f64 * 9.0 - 50.0;
                if i % 2 == 0 {
                    strip(i, Point::new(-60.0, k), Point::new(60.0, k + 4.0))
                } else {
                    strip(i, Point::new(k, -60.0), Point::new(k - 3.0, 60.0))
                }
            })
            .collect();
        let area = vec![Point::new(70.0, 0.0), Point::new(90.0, 0.0), Point::new(90.0, 20.0), Point::new(70.0, 20.0)];
        let maps: Vec<Map> = (0..2)
            .map(|m| {
                Map::new(MapData {
                    id: format!("d{m}"),
                    lanes: lanes[m..].to_vec(),
                    drivable_areas: vec![area.clone()],
                    ..Default::default()
                })
            })
            .collect();
        let mut rng = crate::rng::Rng::new(17);
        let mut hint = DrivableHint::default();
        let (mut on, mut off) = (0, 0);
        for walk in 0..40 {
            let map = &maps[walk % 2];
            // From a point on a lane, along it, drifting off now and then.
            let lane = &map.lanes()[rng.below(map.lanes().len())].centerline;
            let mut c = lane[0] + (lane[1] - lane[0]) * rng.uniform(0.0, 0.5);
            let mut yaw = (lane[1] - lane[0]).heading() + rng.uniform(-0.1, 0.1);
            for _ in 0..60 {
                let corners = crate::geometry::OrientedBox { center: c, yaw, length: 4.5, width: 1.9 }.corners();
                let fresh = map.all_on_drivable_area(&corners, 0.3);
                assert_eq!(map.all_on_drivable_area_from(&corners, 0.3, &mut hint), fresh, "walk {walk} at {c:?}");
                if fresh {
                    on += 1
                } else {
                    off += 1
                }
                yaw += rng.uniform(-0.06, 0.06);
                c = c + Point::from_heading(yaw) * rng.uniform(0.0, 2.5);
            }
        }
        assert!(on > 300 && off > 300, "both answers are tested: {on} on, {off} off");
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
            ..Default::default()
        });
        let back: Map = serde_json::from_str(&serde_json::to_string(&map).unwrap()).unwrap();
        assert_eq!(back, map);
        assert_eq!(back.crosswalk_containing(Point::new(11.0, 1.0)), Some(0));
        assert_eq!(back.nearest_crosswalks(Point::new(20.0, 0.0), 10.0, 5), vec![(0, 7.0)]);
        assert_eq!(back.nearest_lanes(Point::new(25.0, 3.0), 5.0, 5), vec![(LaneId(0), 3.0)]);
    }
}
