//! `idm` at a hand-built crossroads: it halts at a stop sign before going on, waits at a yield
//! line for a car with priority, and stops for a pedestrian on a crosswalk, and does none of it
//! where nothing asks for it.

use harness::runner::{simulate, SceneRun, SimConfig};
use scenarios::{
    AgentKind, AgentState, Crosswalk, EgoState, Extent, Frame, Lane, LaneId, Map, MapData, Point, Scene, TrafficControl,
};

/// Where the approach lane ends (the stop or yield line), on the y axis.
const LINE_Y: f64 = -5.0;
/// The crosswalk across the exit lane, from y = 10 to y = 14.
const CROSSWALK_Y: (f64, f64) = (10.0, 14.0);

fn lane(id: u32, pts: Vec<Point>, control: TrafficControl, in_junction: bool) -> Lane {
    let (a, b) = (pts[0], pts[pts.len() - 1]);
    let n = Point::new(-(b.y - a.y), b.x - a.x) * (1.75 / a.distance(b));
    Lane {
        id: LaneId(id),
        source_id: String::new(),
        left_boundary: pts.iter().map(|p| *p + n).collect(),
        right_boundary: pts.iter().map(|p| *p - n).collect(),
        centerline: pts,
        successors: vec![],
        predecessors: vec![],
        left_neighbours: vec![],
        right_neighbours: vec![],
        traffic_control: control,
        in_junction,
        speed_limit_mps: None,
    }
}

/// A north-south road through a crossroads at the origin, its approach ending under `control`,
/// and an east-west road across it; `agents(k)` are the other road users at frame `k`. The
/// logged ego drives north through it at 8 m/s without stopping.
fn crossroads(control: TrafficControl, agents: impl Fn(usize) -> Vec<AgentState>) -> Scene {
    let mut approach = lane(0, vec![Point::new(0.0, -60.0), Point::new(0.0, LINE_Y)], control, false);
    let mut connector = lane(1, vec![Point::new(0.0, LINE_Y), Point::new(0.0, 5.0)], TrafficControl::None, true);
    let mut exit = lane(2, vec![Point::new(0.0, 5.0), Point::new(0.0, 220.0)], TrafficControl::None, false);
    approach.successors = vec![LaneId(1)];
    connector.predecessors = vec![LaneId(0)];
    connector.successors = vec![LaneId(2)];
    exit.predecessors = vec![LaneId(1)];
    let cross = lane(3, vec![Point::new(-150.0, -1.75), Point::new(150.0, -1.75)], TrafficControl::None, false);
    let map = Map::new(MapData {
        id: "crossroads".into(),
        lanes: vec![approach, connector, exit, cross],
        crosswalks: vec![Crosswalk {
            polygon: vec![
                Point::new(-4.0, CROSSWALK_Y.0),
                Point::new(4.0, CROSSWALK_Y.0),
                Point::new(4.0, CROSSWALK_Y.1),
                Point::new(-4.0, CROSSWALK_Y.1),
            ],
        }],
        stop_lines: vec![],
        ..Default::default()
    });
    let frames = (0..250)
        .map(|k| Frame {
            timestamp_s: k as f64 * 0.1,
            ego: EgoState { position: Point::new(0.0, -40.0 + 0.8 * k as f64), yaw_rad: FRAC_PI_2, speed_mps: 8.0 },
            agents: agents(k),
            traffic_lights: vec![],
        })
        .collect();
    Scene::hand_built("crossroads", 0.1, Some(map), frames)
}

use std::f64::consts::FRAC_PI_2;

fn drive(scene: &Scene) -> SceneRun {
    let mut idm = planners::create("idm").unwrap();
    let mut runs = simulate(idm.as_mut(), &[(0, scene)], 0, &SimConfig::default(), |_| {});
    let run = runs.remove(0);
    assert!(run.error.is_none(), "{:?}", run.error);
    run
}

/// The ego's front (its centre plus half its length along y, as it drives north).
fn front_y(run: &SceneRun, k: usize) -> f64 {
    run.poses[k].position.y + 0.5 * Extent::L5KIT_EGO.length_m
}

/// A car driving east across the junction at 10 m/s, at the origin at `at_s`.
fn crossing_car(k: usize, at_s: f64) -> AgentState {
    AgentState {
        track_id: 5,
        kind: AgentKind::Car,
        centroid: Point::new(10.0 * (k as f64 * 0.1 - at_s), -1.75),
        yaw_rad: 0.0,
        extent: Extent { length_m: 4.5, width_m: 1.8 },
        velocity_mps: Point::new(10.0, 0.0),
    }
}

#[test]
fn halts_at_a_stop_sign_then_drives_on() {
    let run = drive(&crossroads(TrafficControl::Stop, |_| vec![]));
    let near_line = (0..run.poses.len()).filter(|&k| (front_y(&run, k) - LINE_Y).abs() < 4.0);
    let slowest = near_line.map(|k| run.poses[k].speed_mps).fold(f64::INFINITY, f64::min);
    assert!(slowest < 0.3, "slowest at the stop line: {slowest:.2} m/s");
    assert!(run.poses.last().unwrap().position.y > 40.0, "it goes on after the halt");

    let free = drive(&crossroads(TrafficControl::None, |_| vec![]));
    let slowest = free.poses.iter().map(|p| p.speed_mps).fold(f64::INFINITY, f64::min);
    assert!(slowest > 5.0, "no sign, no halt: slowest {slowest:.2} m/s");
}

#[test]
fn waits_at_a_yield_line_for_a_car_with_priority() {
    // The car crosses at 6 s; the ego, at 8 m/s from 35 m before the line, would be there at 4.4 s.
    let run = drive(&crossroads(TrafficControl::Yield, |k| vec![crossing_car(k, 6.0)]));
    let entered = (0..run.poses.len()).find(|&k| front_y(&run, k) > LINE_Y + 0.5).unwrap();
    // The car's tail leaves the ego's lane at 6.4 s.
    assert!(
        entered as f64 * 0.1 > 6.0,
        "entered the junction at {:.1} s, before the car had passed",
        entered as f64 * 0.1
    );
    assert_eq!(run.metrics.cf_frames + run.metrics.cs_frames + run.metrics.cr_frames, 0);
    assert!(run.poses.last().unwrap().position.y > 40.0, "it goes once the car has passed");

    // A car that has long passed leaves no reason to wait.
    let free = drive(&crossroads(TrafficControl::Yield, |k| vec![crossing_car(k, -10.0)]));
    let slowest = free.poses.iter().map(|p| p.speed_mps).fold(f64::INFINITY, f64::min);
    assert!(slowest > 5.0, "nothing to yield to: slowest {slowest:.2} m/s");
}

#[test]
fn stops_for_a_pedestrian_on_a_crosswalk() {
    // Walking east across the exit lane at 0.5 m/s from x = -4 m: on the crosswalk for 16 s.
    let walker = |k: usize| {
        let t = k as f64 * 0.1;
        if t > 16.0 {
            return vec![];
        }
        vec![AgentState {
            track_id: 9,
            kind: AgentKind::Pedestrian,
            centroid: Point::new(-4.0 + 0.5 * t, 12.0),
            yaw_rad: 0.0,
            extent: Extent { length_m: 0.5, width_m: 0.5 },
            velocity_mps: Point::new(0.5, 0.0),
        }]
    };
    let run = drive(&crossroads(TrafficControl::None, walker));
    let before = (0..160).map(|k| front_y(&run, k)).fold(f64::NEG_INFINITY, f64::max);
    assert!(before < CROSSWALK_Y.0, "the front reached y = {before:.1} m while the crosswalk was in use");
    assert!(run.poses.last().unwrap().position.y > CROSSWALK_Y.1 + 10.0, "it crosses once the crosswalk is free");
    assert_eq!(run.metrics.cf_frames + run.metrics.cs_frames, 0);
}
