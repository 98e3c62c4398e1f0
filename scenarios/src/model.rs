//! The scene model every source converts into: a scene of frames at a fixed step, each frame
//! with the logged ego, the other agents and the traffic-light states, over one shared map.
//!
//! All quantities are SI: metres, seconds, radians, m/s. Positions are world coordinates (f64).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::columns::{AgentColumns, ColumnsCache, FrameColumns};
use crate::geometry::{OrientedBox, Point};
use crate::map::{LaneId, Map};

/// Length and width of a box, m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Extent {
    /// Along the heading, m.
    pub length_m: f64,
    /// Across the heading, m.
    pub width_m: f64,
}

impl Extent {
    /// A box of this size centred at `center` heading `yaw_rad`: an ego's or agent's footprint.
    pub fn at(self, center: Point, yaw_rad: f64) -> OrientedBox {
        OrientedBox { center, yaw: yaw_rad, length: self.length_m, width: self.width_m }
    }

    /// The ego footprint l5kit uses for its closed-loop metrics (4.87 m × 1.85 m).
    pub const L5KIT_EGO: Extent = Extent { length_m: 4.87, width_m: 1.85 };
}

/// What kind of road user an agent is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum AgentKind {
    /// Passenger car, van, SUV.
    Car,
    /// Bus.
    Bus,
    /// Truck or other large vehicle.
    Truck,
    /// Bicycle with its rider.
    Cyclist,
    /// Person on foot.
    Pedestrian,
    /// Anything else the source names (motorcycle, animal, unknown).
    Other,
}

impl AgentKind {
    /// Every kind, in a fixed order (for tables and stats).
    pub const ALL: [AgentKind; 6] =
        [AgentKind::Car, AgentKind::Bus, AgentKind::Truck, AgentKind::Cyclist, AgentKind::Pedestrian, AgentKind::Other];

    /// Whether the kind drives on lanes (car, bus, truck, cyclist).
    pub fn is_vehicle(self) -> bool {
        matches!(self, AgentKind::Car | AgentKind::Bus | AgentKind::Truck | AgentKind::Cyclist)
    }
}

/// One agent (not the ego) at one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// Track id, unique within the scene and stable across its frames.
    pub track_id: u64,
    /// Kind of road user.
    pub kind: AgentKind,
    /// Centre of the box, m.
    pub centroid: Point,
    /// Heading, rad.
    pub yaw_rad: f64,
    /// Box size.
    pub extent: Extent,
    /// Velocity in the world frame, m/s.
    pub velocity_mps: Point,
}

impl AgentState {
    /// The agent's footprint.
    pub fn footprint(&self) -> OrientedBox {
        self.extent.at(self.centroid, self.yaw_rad)
    }
    /// Speed, m/s.
    pub fn speed_mps(&self) -> f64 {
        self.velocity_mps.norm()
    }
}

/// The logged ego at one frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EgoState {
    /// Centre of the ego box, m.
    pub position: Point,
    /// Heading, rad.
    pub yaw_rad: f64,
    /// Signed speed along the heading, m/s.
    pub speed_mps: f64,
}

impl EgoState {
    /// The state a fraction `w` of the way from `a` to `b` (heading along the shorter turn), for
    /// logs that miss the ego at some step between two recorded ones.
    pub fn lerp(a: &EgoState, b: &EgoState, w: f64) -> EgoState {
        EgoState {
            position: a.position + (b.position - a.position) * w,
            yaw_rad: crate::geometry::wrap_angle(a.yaw_rad + crate::geometry::wrap_angle(b.yaw_rad - a.yaw_rad) * w),
            speed_mps: a.speed_mps + (b.speed_mps - a.speed_mps) * w,
        }
    }

    /// Fills the missing states between recorded ones by [`EgoState::lerp`]; `None` when the
    /// first or the last state is missing.
    pub fn fill_gaps(states: &[Option<EgoState>]) -> Option<Vec<EgoState>> {
        let mut out = Vec::with_capacity(states.len());
        let mut prev: Option<(usize, EgoState)> = None;
        for (k, s) in states.iter().enumerate() {
            match s {
                Some(s) => {
                    prev = Some((k, *s));
                    out.push(*s);
                }
                None => {
                    let (i, a) = prev?;
                    let (j, b) = states.iter().enumerate().skip(k).find_map(|(j, s)| s.map(|s| (j, s)))?;
                    out.push(EgoState::lerp(&a, &b, (k - i) as f64 / (j - i) as f64));
                }
            }
        }
        Some(out)
    }
}

/// The state of a traffic light.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum LightState {
    /// Stop.
    Red,
    /// Stop if you safely can.
    Yellow,
    /// Go.
    Green,
    /// The source does not know.
    Unknown,
}

/// The light that controls one lane at one frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LaneLight {
    /// The controlled lane (its end is where traffic stops).
    pub lane: LaneId,
    /// The light's state.
    pub state: LightState,
}

/// Everything logged at one time step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Time since the scene's first frame, s.
    pub timestamp_s: f64,
    /// The logged ego.
    pub ego: EgoState,
    /// The other agents present in this frame, in the source's order.
    pub agents: Vec<AgentState>,
    /// Lights of controlled lanes; lanes not listed have no known light.
    pub traffic_lights: Vec<LaneLight>,
}

impl Frame {
    /// The state of the light controlling `lane`, if the frame records one.
    pub fn light_of(&self, lane: LaneId) -> Option<LightState> {
        self.traffic_lights.iter().find(|l| l.lane == lane).map(|l| l.state)
    }
}

/// Where a scene came from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SceneOrigin {
    /// The embedded generated urban world.
    Generated {
        /// Generator version ([`crate::generated::GENERATOR_VERSION`] when made).
        version: u32,
        /// Split name (`train` or `heldout`).
        split: String,
        /// Index within the split.
        index: u64,
    },
    /// A real log; `dataset` names it (`lyft-l5`, `waymo-motion`, `argoverse2`), `file` the file.
    Log {
        /// Dataset name.
        dataset: String,
        /// File (relative path as given by the user) the scene was read from.
        file: String,
    },
}

/// Data derived from a scene, made on first use and kept with it ([`Scene::columns`],
/// [`Scene::route`]): not serialised, every one compares equal, and a clone starts empty (a clone
/// may be edited, and must not carry what was derived from the data it had before).
#[derive(Debug)]
pub struct Derived<T>(std::sync::OnceLock<T>);

impl<T> Derived<T> {
    /// The value, made by `make` now if it was not yet.
    pub fn get_or_init(&self, make: impl FnOnce() -> T) -> &T {
        self.0.get_or_init(make)
    }
}

impl<T> Default for Derived<T> {
    fn default() -> Self {
        Derived(std::sync::OnceLock::new())
    }
}

impl<T> Clone for Derived<T> {
    fn clone(&self) -> Self {
        Derived::default()
    }
}

impl<T> PartialEq for Derived<T> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// A scene: frames at a fixed step over one map, with the logged ego and its size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Identifier, unique within a scene set.
    pub id: String,
    /// Source of the scene.
    pub origin: SceneOrigin,
    /// Time between frames, s.
    pub dt_s: f64,
    /// Footprint of the ego.
    pub ego_extent: Extent,
    /// The ego's track id where the source records the ego as one of its tracks (Waymo's SDC
    /// track, Argoverse 2's `AV`); `None` where the ego is logged apart (Lyft, generated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego_track_id: Option<u64>,
    /// The map (shared between scenes of one log).
    pub map: Arc<Map>,
    /// The frames, in time order.
    pub frames: Vec<Frame>,
    /// The agents of `frames` in columns, built on first use ([`Scene::agent_columns`]); start
    /// it as `Default::default()`. Derived data: not serialised, not compared.
    #[serde(skip)]
    pub columns: ColumnsCache,
    /// The route of the logged ego, matched on first use ([`Scene::route`]); start it as
    /// `Default::default()`. Derived data: not serialised, not compared.
    #[serde(skip)]
    pub route: crate::route::RouteCache,
    /// The logged paths of the tracks that move, found on first use ([`Scene::moving_paths`]);
    /// start it as `Default::default()`. Derived data: not serialised, not compared.
    #[serde(skip)]
    pub paths: crate::tracks::PathsCache,
}

impl Scene {
    /// A scene of hand-built `frames` (`dt_s` apart) over `map` (an empty one where `None`),
    /// from a log called `test`, with l5kit's ego footprint: what unit tests of the simulator,
    /// the observations and the planners build their cases on.
    pub fn hand_built(id: &str, dt_s: f64, map: Option<Map>, frames: Vec<Frame>) -> Scene {
        let map = map.unwrap_or_else(|| {
            Map::new(crate::map::MapData {
                id: "m".into(),
                lanes: vec![],
                crosswalks: vec![],
                stop_lines: vec![],
                ..Default::default()
            })
        });
        Scene {
            id: id.into(),
            origin: SceneOrigin::Log { dataset: "test".into(), file: String::new() },
            dt_s,
            ego_extent: Extent::L5KIT_EGO,
            ego_track_id: None,
            map: Arc::new(map),
            frames,
            columns: Default::default(),
            route: Default::default(),
            paths: Default::default(),
        }
    }

    /// The logged paths of the tracks that move ([`crate::tracks::moving_paths`]), found on the
    /// first call and kept with the scene.
    pub fn moving_paths(&self) -> &[crate::tracks::LoggedPath] {
        self.paths.get_or_init(|| crate::tracks::moving_paths(self))
    }

    /// The agents of every frame in columns, built on the first call and kept with the scene
    /// (so every planner and seed run over it shares them).
    pub fn agent_columns(&self) -> &AgentColumns {
        self.columns.get(&self.frames)
    }

    /// The agents of frame `t` in columns.
    ///
    /// # Panics
    /// When the frames were edited in place after the columns were built (their row counts no
    /// longer match): derived data must not silently describe other frames.
    pub fn frame_columns(&self, t: usize) -> FrameColumns<'_> {
        let c = self.agent_columns();
        assert_eq!(
            c.frames(),
            self.frames.len(),
            "scene {}: the agent columns were built before its frames were edited",
            self.id
        );
        let columns = c.frame(t);
        assert_eq!(
            columns.len(),
            self.frames[t].agents.len(),
            "scene {}: the agent columns of frame {t} were built before its frames were edited",
            self.id
        );
        columns
    }

    /// The ordered lanes the logged ego drives through from its first frame to its last
    /// ([`crate::route`]), matched on the first call and kept with the scene.
    pub fn route(&self) -> &[crate::map::LaneId] {
        self.route.get(self)
    }

    /// The ego's footprint at frame `i`.
    pub fn ego_footprint(&self, i: usize) -> OrientedBox {
        let e = &self.frames[i].ego;
        self.ego_extent.at(e.position, e.yaw_rad)
    }

    /// The logged ego path (positions of every frame).
    pub fn ego_path(&self) -> Vec<Point> {
        self.frames.iter().map(|f| f.ego.position).collect()
    }

    /// Agents of frame `i` whose centroid is within `radius_m` of `p`, nearest first.
    pub fn agents_within(&self, i: usize, p: Point, radius_m: f64) -> Vec<&AgentState> {
        let mut v: Vec<(f64, &AgentState)> =
            self.frames[i].agents.iter().map(|a| (a.centroid.distance(p), a)).filter(|(d, _)| *d <= radius_m).collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.track_id.cmp(&b.1.track_id)));
        v.into_iter().map(|(_, a)| a).collect()
    }
}
