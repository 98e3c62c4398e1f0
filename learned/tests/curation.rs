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
