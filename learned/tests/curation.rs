//! Which logged waits BC-perturb leaves out (`Profile::curate_waits`): hand-built scenes where
//! the ego waits at rest with the way clear or held, on lanes of each control.

use std::f64::consts::FRAC_PI_2;

mod common;

use common::lane;
use learned::samples::{curated_refs, sample_refs, unexplained_wait};
use scenarios::{
    AgentKind, AgentState, EgoState, Extent, Frame, LaneId, LaneLight, LightState, Map, MapData, Point, Scene,
    TrafficControl,
};

/// Frames of each scene, and the horizon the tests look over.
const FRAMES: usize = 30;
const HORIZON: usize = 12;

/// A northbound lane along `x` from y = −50 m to 50 m.
fn northbound(id: u32, x: f64, control: TrafficControl) -> scenarios::Lane {
    lane(id, Point::new(x, -50.0), Point::new(x, 50.0), control)
}

fn car(id: u64, x: f64, y: f64) -> AgentState {
    AgentState {
        track_id: id,
        kind: AgentKind::Car,
        centroid: Point::new(x, y),
        yaw_rad: FRAC_PI_2,
        extent: Extent { length_m: 4.5, width_m: 1.8 },
        velocity_mps: Point::new(0.0, 0.0),
    }
}

/// Three parallel northbound lanes (x = 0 signalised, x = 20 uncontrolled, x = 40 ending at a
/// stop sign, x = 60 none: off the map); the ego at `x` heading north, at y(t) (its speed the
/// step's), with `agents` in every frame and lane 0's light `light`.
fn scene(x: f64, y: impl Fn(usize) -> f64, agents: Vec<AgentState>, light: LightState) -> Scene {
    let map = Map::new(MapData {
        id: "three lanes".into(),
        lanes: vec![
            northbound(0, 0.0, TrafficControl::Signal),
            northbound(1, 20.0, TrafficControl::None),
            northbound(2, 40.0, TrafficControl::Stop),
        ],
        ..Default::default()
    });
    let frames = (0..FRAMES)
        .map(|t| Frame {
            timestamp_s: t as f64 * 0.1,
            ego: EgoState { position: Point::new(x, y(t)), yaw_rad: FRAC_PI_2, speed_mps: (y(t + 1) - y(t)) / 0.1 },
            agents: agents.clone(),
            traffic_lights: vec![LaneLight { lane: LaneId(0), state: light }],
        })
        .collect();
    Scene::hand_built("waits", 0.1, Some(map), frames)
}

fn at_rest(_: usize) -> f64 {
    0.0
}

#[test]
fn a_wait_with_the_way_clear_and_no_light_holding_it_is_left_out() {
    for (x, light) in
        [(0.0, LightState::Green), (20.0, LightState::Red), (40.0, LightState::Red), (60.0, LightState::Red)]
    {
        let s = scene(x, at_rest, vec![], light);
        assert!(unexplained_wait(&s, 5, HORIZON), "lane at x = {x}, lane 0 {light:?}");
    }
}

#[test]
fn a_light_that_holds_the_lane_explains_the_wait() {
    for light in [LightState::Red, LightState::Yellow, LightState::Unknown] {
        assert!(!unexplained_wait(&scene(0.0, at_rest, vec![], light), 5, HORIZON), "{light:?}");
    }
}

#[test]
fn an_agent_ahead_in_the_way_explains_the_wait_and_one_behind_or_beside_does_not() {
    let ahead = scene(20.0, at_rest, vec![car(1, 20.5, 12.0)], LightState::Green);
    assert!(!unexplained_wait(&ahead, 5, HORIZON));
    let far_ahead = scene(20.0, at_rest, vec![car(1, 20.0, 30.0)], LightState::Green);
    assert!(unexplained_wait(&far_ahead, 5, HORIZON));
    let behind = scene(20.0, at_rest, vec![car(1, 20.0, -8.0)], LightState::Green);
    assert!(unexplained_wait(&behind, 5, HORIZON));
    let beside = scene(20.0, at_rest, vec![car(1, 25.0, 6.0)], LightState::Green);
    assert!(unexplained_wait(&beside, 5, HORIZON));
}

#[test]
fn starts_and_motion_are_never_left_out() {
    // Off from rest at frame 10 at 2 m/s²: 0.49 m on 1.2 s after frame 5, 0.09 m after frame 1.
    let starts = |t: usize| if t <= 10 { 0.0 } else { ((t - 10) as f64 * 0.1).powi(2) };
    let s = scene(20.0, starts, vec![], LightState::Green);
    assert!(unexplained_wait(&s, 1, HORIZON), "still within 0.3 m 1.2 s later");
    assert!(!unexplained_wait(&s, 5, HORIZON), "a start within the horizon");
    let moving = scene(20.0, |t| t as f64, vec![], LightState::Green);
    assert!(!unexplained_wait(&moving, 5, HORIZON));
    // Without the horizon's frames there is nothing to judge by.
    assert!(!unexplained_wait(&scene(20.0, at_rest, vec![], LightState::Green), FRAMES - 5, HORIZON));
}

#[test]
fn curation_drops_exactly_the_unexplained_waits() {
    let scenes = vec![
        scene(0.0, at_rest, vec![], LightState::Red),
        scene(20.0, at_rest, vec![], LightState::Green),
        scene(20.0, |t| t as f64, vec![], LightState::Green),
    ];
    let all = sample_refs(&scenes, HORIZON);
    let kept = curated_refs(&scenes, all.clone(), HORIZON);
    let per_scene = |refs: &[learned::samples::SampleRef], s: usize| refs.iter().filter(|r| r.scene == s).count();
    assert_eq!(per_scene(&all, 0), FRAMES - 1 - HORIZON);
    assert_eq!(per_scene(&kept, 0), per_scene(&all, 0), "held by the red light");
    assert_eq!(per_scene(&kept, 1), 0, "at rest with the way ahead clear");
    assert_eq!(per_scene(&kept, 2), per_scene(&all, 2), "driving");
    assert!(kept.iter().all(|r| all.contains(r)));
}

/// A junction north of the ego: its northbound approach (lane 0, y −50 → 0, uncontrolled), the
/// straight connector (lane 1, y 0 → 20), the exit (lane 2, y 20 → 80), and a connector from
/// the west crossing it at y = 10 (lane 3, from lane 4); a crosswalk across the connector at y
/// 14 → 17, 12 m wide. The ego waits at (20, −3) for 40 frames, then drives north through the
/// junction at 10 m/s, so its route is lanes 0, 1, 2; `agents` are in every frame.
fn junction_wait(agents: Vec<AgentState>) -> Scene {
    let p = Point::new;
    let mut lanes = vec![
        lane(0, p(20.0, -50.0), p(20.0, 0.0), TrafficControl::None),
        lane(1, p(20.0, 0.0), p(20.0, 20.0), TrafficControl::None),
        lane(2, p(20.0, 20.0), p(20.0, 80.0), TrafficControl::None),
        lane(3, p(0.0, 10.0), p(40.0, 10.0), TrafficControl::None),
        lane(4, p(-50.0, 10.0), p(0.0, 10.0), TrafficControl::None),
    ];
    for (l, pred) in [(1, 0), (2, 1), (3, 4)] {
        lanes[l].predecessors = vec![LaneId(pred)];
        lanes[pred as usize].successors = vec![LaneId(l as u32)];
    }
    lanes[1].in_junction = true;
    lanes[3].in_junction = true;
    let crosswalk = scenarios::Crosswalk { polygon: vec![p(14.0, 14.0), p(26.0, 14.0), p(26.0, 17.0), p(14.0, 17.0)] };
    let map = Map::new(MapData { id: "junction".into(), lanes, crosswalks: vec![crosswalk], ..Default::default() });
    let y = |t: usize| if t < 40 { -3.0 } else { -3.0 + (t - 40) as f64 };
    let frames = (0..80)
        .map(|t| Frame {
            timestamp_s: t as f64 * 0.1,
            ego: EgoState { position: Point::new(20.0, y(t)), yaw_rad: FRAC_PI_2, speed_mps: (y(t + 1) - y(t)) / 0.1 },
            agents: agents.clone(),
            traffic_lights: vec![],
        })
        .collect();
    Scene::hand_built("junction wait", 0.1, Some(map), frames)
}

#[test]
fn a_movement_given_way_explains_the_wait_and_the_observation_shows_it() {
    use learned::observation::{ObsInput, ObservationBatch, BLOCKED_MOVEMENT_TYPE, FIRST_CROSSWALK, FIRST_LANE};
    // Both blockers are off the corridor ahead (more than 3 m aside of the ego's heading).
    let pedestrian = AgentState { kind: AgentKind::Pedestrian, ..car(7, 24.5, 15.5) };
    let crossing = AgentState { yaw_rad: 0.0, ..car(8, 8.0, 10.0) };
    let beside_the_crosswalk = AgentState { kind: AgentKind::Pedestrian, ..car(9, 28.0, 15.5) };
    let blocked_types = |s: &Scene| {
        let b = ObservationBatch::build(&[ObsInput::from_log(s, 5)]);
        b.types[FIRST_LANE..FIRST_CROSSWALK].iter().filter(|&&t| t as i64 == BLOCKED_MOVEMENT_TYPE).count()
    };
    for (agents, what) in [(vec![pedestrian], "a pedestrian on the crosswalk"), (vec![crossing], "a crossing car")] {
        let s = junction_wait(agents);
        assert_eq!(s.route(), &[LaneId(0), LaneId(1), LaneId(2)]);
        assert!(!unexplained_wait(&s, 5, HORIZON), "{what}");
        assert_eq!(blocked_types(&s), 1, "{what}: the route's connector shows it");
    }
    for s in [junction_wait(vec![]), junction_wait(vec![beside_the_crosswalk])] {
        assert!(unexplained_wait(&s, 5, HORIZON));
        assert_eq!(blocked_types(&s), 0);
    }
}
