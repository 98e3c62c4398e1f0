//! Hand-built map parts shared by the integration tests.

use scenarios::{Lane, LaneId, Point, TrafficControl};

/// A straight lane from `from` to `to`, 3.5 m wide, with no links and no speed limit.
pub fn lane(id: u32, from: Point, to: Point, control: TrafficControl) -> Lane {
    let n = Point::new(-(to.y - from.y), to.x - from.x) * (1.75 / from.distance(to));
    Lane {
        id: LaneId(id),
        source_id: format!("lane{id}"),
        centerline: vec![from, to],
        left_boundary: vec![from + n, to + n],
        right_boundary: vec![from - n, to - n],
        successors: vec![],
        predecessors: vec![],
        left_neighbours: vec![],
        right_neighbours: vec![],
        traffic_control: control,
        in_junction: false,
        speed_limit_mps: None,
    }
}
