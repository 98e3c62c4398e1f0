//! The vectorized observation of a hand-built scene: agents and lanes land at the ego-frame
//! coordinates worked out by hand, with the right masks and types.

use std::f64::consts::FRAC_PI_2;

mod common;

use common::lane;
use learned::observation::*;
use scenarios::{
    AgentKind, AgentState, Crosswalk, EgoState, Extent, Frame, LaneId, LaneLight, LightState, Map, MapData, Point,
    Scene, TrafficControl,
};

fn agent(id: u64, kind: AgentKind, x: f64, y: f64, yaw: f64) -> AgentState {
    AgentState {
        track_id: id,
        kind,
        centroid: Point::new(x, y),
        yaw_rad: yaw,
        extent: Extent { length_m: 4.5, width_m: 1.8 },
        velocity_mps: Point::new(0.0, 0.0),
    }
}

/// The ego drives north (yaw π/2) along x = 10 at 1 m per frame; frame 3 has it at (10, 5).
fn scene() -> Scene {
    let mut own = lane(0, Point::new(10.0, -20.0), Point::new(10.0, 60.0), TrafficControl::Signal);
    own.speed_limit_mps = Some(13.9);
    let map = Map::new(MapData {
        id: "m".into(),
        lanes: vec![
            // Along the ego's path, signalised, 13.9 m/s; 80 m long so its far end is beyond 35 m.
            own,
            // A crossing road 20 m ahead, ending at a stop sign.
            lane(1, Point::new(-10.0, 25.0), Point::new(30.0, 25.0), TrafficControl::Stop),
            // Far away: not retrieved.
            lane(2, Point::new(200.0, 0.0), Point::new(210.0, 0.0), TrafficControl::None),
        ],
        crosswalks: vec![Crosswalk {
            polygon: vec![Point::new(8.0, 15.0), Point::new(12.0, 15.0), Point::new(12.0, 18.0), Point::new(8.0, 18.0)],
        }],
        stop_lines: vec![],
        ..Default::default()
    });
    let frames = (0..6)
        .map(|t| {
            let mut agents = vec![
                // 10 m ahead of the ego, same heading, present in every frame.
                agent(7, AgentKind::Car, 10.0, 15.0 + t as f64 - 3.0, FRAC_PI_2),
                // Far: never within 35 m.
                agent(8, AgentKind::Car, 300.0, 0.0, 0.0),
            ];
            // A pedestrian 3 m to the ego's left, facing east, seen only from frame 2 on.
            if t >= 2 {
                agents.push(agent(9, AgentKind::Pedestrian, 7.0, 5.0, 0.0));
            }
            Frame {
                timestamp_s: t as f64 * 0.1,
                ego: EgoState { position: Point::new(10.0, 2.0 + t as f64), yaw_rad: FRAC_PI_2, speed_mps: 10.0 },
                agents,
                traffic_lights: vec![LaneLight { lane: LaneId(0), state: LightState::Red }],
            }
        })
        .collect();
    Scene::hand_built("hand", 0.1, Some(map), frames)
}

fn close(a: [f32; 3], b: [f64; 3]) -> bool {
    a.iter().zip(b).all(|(x, y)| (*x as f64 - y).abs() < 1e-4)
}

#[test]
fn agents_lanes_and_crosswalks_land_in_the_ego_frame() {
    let s = scene();
    let b = ObservationBatch::build(&[ObsInput::from_log(&s, 3)]);
    assert_eq!(b.len, 1);
    assert_eq!(b.points.len(), ELEMENTS * POINTS * FEATURES);

    // Ego: the origin now, 1 m behind one frame ago; nothing else.
    assert!(close(b.point(0, 0, 0), [0.0, 0.0, 0.0]) && b.available(0, 0, 0));
    assert!(close(b.point(0, 0, 1), [-1.0, 0.0, 0.0]) && b.available(0, 0, 1));
    assert!((2..POINTS).all(|p| !b.available(0, 0, p)));
    assert_eq!(b.element_type(0, 0), 0);
    assert!((b.speed_mps[0] - 10.0).abs() < 1e-6);

    // Nearest agent first: the pedestrian (3 m to the left, facing east = −π/2 relative), then the
    // car 10 m ahead. The far car is absent.
    let (ped, car) = (FIRST_AGENT, FIRST_AGENT + 1);
    assert_eq!(b.element_type(0, ped), 4);
    assert!(close(b.point(0, ped, 0), [0.0, 3.0, -FRAC_PI_2]));
    assert!(b.available(0, ped, 1) && !b.available(0, ped, 2) && !b.available(0, ped, 3), "seen from frame 2 on");
    assert_eq!(b.element_type(0, car), 2);
    // The car moves with the ego, so it is 10 m ahead in every frame; frame t−k in the current
    // ego frame is 10 − k m ahead.
    for k in 0..AGENT_FRAMES {
        assert!(close(b.point(0, car, k), [10.0 - k as f64, 0.0, 0.0]), "frame t-{k}: {:?}", b.point(0, car, k));
        assert!(b.available(0, car, k));
    }
    assert!((AGENT_FRAMES..POINTS).all(|p| !b.available(0, car, p)));
    for j in 2..AGENTS {
        let e = FIRST_AGENT + j;
        assert!((0..POINTS).all(|p| !b.available(0, e, p)), "agent slot {j} is empty");
        assert_eq!(b.element_type(0, e), 1);
    }

    // Lanes: the ego's own (distance 0, red light → 8, on the logged route → + 8) before the
    // crossing road (20 m ahead, a stop sign → 11, off the route); the far lane is absent.
    let (own, cross) = (FIRST_LANE, FIRST_LANE + 1);
    assert_eq!(s.route(), &[LaneId(0)][..], "the ego drives lane 0 only");
    assert_eq!(b.element_type(0, own), 8 + ROUTE_TYPE_OFFSET);
    assert_eq!(b.element_type(0, cross), 11);
    // The own lane's 20 points run from (−25, 0) to (55, 0) every 80/19 m, with its speed limit;
    // only those within 35 m of the ego are available (unavailable points are all zero, as every
    // padding).
    for p in 0..POINTS {
        let x = -25.0 + 80.0 * p as f64 / 19.0;
        let within = x.abs() < 35.0;
        let want = if within { [x, 0.0, 13.9] } else { [0.0; 3] };
        assert!(close(b.point(0, own, p), want), "point {p}: {:?}", b.point(0, own, p));
        assert_eq!(b.available(0, own, p), within, "point {p} at x = {x}");
    }
    assert_eq!((0..POINTS).filter(|&p| b.available(0, own, p)).count(), 15);
    // The crossing road is 20 m ahead, running from the ego's left (y = 20) to its right (y = −20).
    assert!(close(b.point(0, cross, 0), [20.0, 20.0, 0.0]));
    assert!(close(b.point(0, cross, 19), [20.0, -20.0, 0.0]));
    assert!((FIRST_LANE + 2..FIRST_CROSSWALK).all(|e| (0..POINTS).all(|p| !b.available(0, e, p))));

    // The crosswalk: its four vertices, 10–13 m ahead.
    let cw = FIRST_CROSSWALK;
    assert_eq!(b.element_type(0, cw), 10);
    assert!(close(b.point(0, cw, 0), [10.0, 2.0, 0.0]));
    assert!(close(b.point(0, cw, 2), [13.0, -2.0, 0.0]));
    assert!((0..4).all(|p| b.available(0, cw, p)) && (4..POINTS).all(|p| !b.available(0, cw, p)));
}

#[test]
fn the_first_frame_has_a_constant_velocity_history_and_a_green_light_changes_the_lane_type() {
    let mut s = scene();
    s.frames[0].traffic_lights[0].state = LightState::Green;
    let b = ObservationBatch::build(&[ObsInput::from_log(&s, 0), ObsInput::from_log(&s, 3)]);
    assert_eq!(b.len, 2);
    // No frame before the first: the ego a step behind at its speed (10 m/s, 0.1 s) stands in.
    assert!(b.available(0, 0, 1) && close(b.point(0, 0, 1), [-1.0, 0.0, 0.0]), "{:?}", b.point(0, 0, 1));
    assert!((1..AGENT_FRAMES).all(|k| !b.available(0, FIRST_AGENT, k)));
    let route = ROUTE_TYPE_OFFSET;
    assert_eq!(b.element_type(0, FIRST_LANE), 6 + route, "green");
    assert_eq!(b.element_type(1, FIRST_LANE), 8 + route, "the second observation is at frame 3: red");
}

#[test]
fn past_motion_dropout_hides_only_the_ego_history_of_that_observation() {
    let s = scene();
    let mut b = ObservationBatch::build(&[ObsInput::from_log(&s, 3), ObsInput::from_log(&s, 3)]);
    let before = b.clone();
    b.drop_ego_history(0);
    assert!(!b.available(0, 0, 1) && b.point(0, 0, 1) == [0.0; 3]);
    assert!(b.available(0, 0, 0) && b.available(1, 0, 1), "the ego now and the other observation stay");
    assert_eq!(b.point(1, 0, 1), before.point(1, 0, 1));
    assert_eq!(b.point(0, FIRST_AGENT + 1, 1), before.point(0, FIRST_AGENT + 1, 1), "agents' histories stay");
}

#[test]
fn the_route_is_flagged_and_its_lanes_come_first() {
    let s = scene();
    // Shown no route (`bench run --route off`), no lane is flagged.
    let hidden = ObsInput { route: &[], ..ObsInput::from_log(&s, 3) };
    // A route through the crossing road: it comes first, flagged, though 20 m away.
    let crossing = [LaneId(1)];
    let other = ObsInput { route: &crossing, ..ObsInput::from_log(&s, 3) };
    let b = ObservationBatch::build(&[hidden, other]);
    assert_eq!((b.element_type(0, FIRST_LANE), b.element_type(0, FIRST_LANE + 1)), (8, 11));
    assert_eq!((b.element_type(1, FIRST_LANE), b.element_type(1, FIRST_LANE + 1)), (11 + ROUTE_TYPE_OFFSET, 8));
    assert!(close(b.point(1, FIRST_LANE, 0), [20.0, 20.0, 0.0]), "the crossing road, no speed limit known");
    // Every type is below the embedding's size.
    assert!(b.types.iter().all(|&t| (t as i64) < TYPES));
}

#[test]
fn batches_do_not_depend_on_the_thread_count() {
    let scenes = scenarios::set::generate_range(scenarios::generated::Split::Heldout, 0, 2).unwrap();
    let inputs: Vec<ObsInput<'_>> =
        scenes.iter().flat_map(|s| (0..s.frames.len()).step_by(20).map(move |t| ObsInput::from_log(s, t))).collect();
    let one =
        rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| ObservationBatch::build(&inputs));
    let two =
        rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(|| ObservationBatch::build(&inputs));
    assert_eq!(one, two);
    // A batch rebuilt in place keeps nothing of what it held before: each slot here holds frame
    // after frame of both scenes in turn, its neighbourhood and agent memory reused throughout.
    let mut reused = one.clone();
    for start in 1..inputs.len() {
        let window = &inputs[start..(start + 5).min(inputs.len())];
        reused.rebuild(window);
        assert_eq!(reused, ObservationBatch::build(window), "window from input {start}");
    }
    // Real scenes fill the observation: agents and lanes are present.
    assert!(one.avail.iter().filter(|a| **a != 0).count() > inputs.len() * 100);
    // A rebuild clears what the slot's last build wrote: after a full observation, an ego far
    // from everything leaves only its own two points.
    let far = WorldPose { x: 1e6, y: 1e6, yaw_rad: 0.0 };
    let empty = [ObsInput::at_frame(&scenes[0], 40, far, Some(far), 3.0)];
    reused.rebuild(&inputs[2..3]);
    assert!(reused.avail.iter().filter(|a| **a != 0).count() > 100);
    reused.rebuild(&empty);
    assert_eq!(reused, ObservationBatch::build(&empty));
    assert_eq!(reused.avail.iter().filter(|a| **a != 0).count(), 2);
    assert!(reused.points.iter().all(|p| *p == 0.0), "the ego's points are the origin, the rest cleared");
}

/// Crowds on a 5 m grid around the ego (so many agents tie on distance), with track ids drawn
/// from a small pool (so a track appears in several frames and twice in one frame) and more than
/// 30 agents in range: the selection through the columns is the plain sort's, and each chosen
/// agent's points are its first row in each frame.
#[test]
fn the_columns_choose_the_agents_the_plain_sort_chooses() {
    let mut rng = scenarios::rng::Rng::new(21);
    let kinds = [AgentKind::Car, AgentKind::Pedestrian, AgentKind::Cyclist, AgentKind::Truck];
    let mut s = scene();
    for f in s.frames.iter_mut() {
        f.agents = (0..90)
            .map(|_| {
                let (x, y) = (10.0 + 5.0 * (rng.below(17) as f64 - 8.0), 5.0 + 5.0 * (rng.below(17) as f64 - 8.0));
                agent(rng.below(60) as u64, kinds[rng.below(4)], x, y, rng.uniform(-3.0, 3.0))
            })
            .collect();
    }
    let mut full = 0;
    // One batch rebuilt for every input, as a planner keeps it: the same as a fresh one each time.
    let mut reused = ObservationBatch::default();
    for t in 0..s.frames.len() {
        for shift in [0.0, 2.5, 7.0] {
            let ego = WorldPose { x: 10.0 + shift, y: 5.0 - shift, yaw_rad: 0.3 * shift };
            let input = ObsInput::at_frame(&s, t, ego, None, 5.0);
            let chosen = input.select_agents();
            let plain = select_agents(ego, &input.agents);
            let ids: Vec<(u64, AgentKind)> = chosen.iter().map(|c| (c.0, c.1)).collect();
            assert_eq!(ids, plain, "frame {t}, shift {shift}");
            full += (chosen.len() == AGENTS) as usize;
            let b = ObservationBatch::build(&[input]);
            reused.rebuild(&[ObsInput::at_frame(&s, t, ego, None, 5.0)]);
            assert_eq!(reused, b, "frame {t}, shift {shift}: the reused batch");
            let now = harness::kinematics::LocalFrame::of(&ego.ego_pose());
            for (j, (id, _, _)) in chosen.iter().enumerate() {
                for age in 0..AGENT_FRAMES {
                    let first = t.checked_sub(age).and_then(|f| s.frames[f].agents.iter().find(|a| a.track_id == *id));
                    assert_eq!(b.available(0, FIRST_AGENT + j, age), first.is_some());
                    if let Some(a) = first {
                        let l = now.pose(a.centroid, a.yaw_rad);
                        assert_eq!(
                            b.point(0, FIRST_AGENT + j, age),
                            [l.x as f32, l.y as f32, l.yaw_rad as f32],
                            "frame {t}, agent {id}, age {age}"
                        );
                    }
                }
            }
        }
    }
    assert!(full > 10, "the crowd fills all {AGENTS} slots often ({full})");
}
