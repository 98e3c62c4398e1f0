//! The boundary between planners and the simulator.
//!
//! A planner sees each scene only through an [`EgoView`]: the simulated ego and its own
//! simulated history, the other agents up to now (as logged, or as simulated where they react,
//! [`crate::agents`]), the current traffic lights, the map,
//! and (unless the run hides them, `--route off`) the route and the goal as nuPlan and Waymax
//! give them: the lanes the logged ego drives through and its last logged pose. Never any other
//! future of the log, and never the logged ego. It answers with a [`Plan`] per
//! scene. Scenes of a batch are stepped in lockstep, so a learned planner makes one forward pass
//! per frame for all of them.

use std::sync::Arc;

use scenarios::columns::FrameColumns;
use scenarios::{AgentState, Extent, LaneId, LaneLight, Map, Scene};

use crate::agents::SimulatedAgents;
use crate::kinematics::{Action, EgoPose, LocalPose};

/// What a planner is told about a scene before the batch starts.
#[derive(Clone, Debug)]
pub struct SceneInfo {
    /// Scene id.
    pub id: String,
    /// Time step, s.
    pub dt_s: f64,
    /// Ego footprint.
    pub ego_extent: Extent,
    /// The scene's map.
    pub map: Arc<Map>,
    /// The route ([`EgoView::route`]); empty where the run hides it.
    pub route: Vec<LaneId>,
    /// The goal ([`EgoView::goal`]); `None` where the run hides it.
    pub goal: Option<EgoPose>,
}

impl SceneInfo {
    /// The information of `scene`, route and goal included.
    pub fn of(scene: &Scene) -> Self {
        let goal = scene.frames.last().map(|f| EgoPose::from(&f.ego));
        SceneInfo {
            id: scene.id.clone(),
            dt_s: scene.dt_s,
            ego_extent: scene.ego_extent,
            map: scene.map.clone(),
            route: scene.route().to_vec(),
            goal,
        }
    }

    /// The same information with the route and goal shown or hidden (`--route off`).
    pub fn with_route(mut self, shown: bool) -> Self {
        if !shown {
            self.route.clear();
            self.goal = None;
        }
        self
    }
}

/// A planner's answer for one scene at one frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Plan {
    /// Execute this control for one step.
    Action(Action),
    /// Future poses in the current ego frame, one per step; the first is turned into an action by
    /// the inverse dynamics ([`crate::kinematics::inverse_dynamics`]).
    Trajectory(Vec<LocalPose>),
    /// Put the ego where the log has it next frame. Only the `log-replay` calibration planner
    /// uses it: it is l5kit's `use_ego_gt`, the row that shows what a perfect imitation scores.
    FollowLog,
}

/// Why a planner could not plan.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// The planner does not exist or cannot be built.
    #[error("planner `{name}`: {reason}")]
    Unavailable {
        /// Planner name.
        name: String,
        /// Why.
        reason: String,
    },
    /// The planner failed while planning.
    #[error("planner `{name}` failed: {reason}")]
    Failed {
        /// Planner name.
        name: String,
        /// Why.
        reason: String,
    },
}

/// A planner: anything that turns views of scenes into plans.
pub trait Planner: Send {
    /// Name, as in the registry and in result tables.
    fn name(&self) -> &str;
    /// Called before a batch of scenes starts; the seed drives any sampling.
    fn reset(&mut self, scenes: &[SceneInfo], seed: u64) -> Result<(), PlannerError>;
    /// One plan per view, all at the same frame index (lockstep batch), in the order of `views`.
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError>;
    /// Whether the planner's plans do not depend on the seed (the rule baselines): a run then
    /// simulates it at its first seed only and records the other seeds as skipped, since their
    /// results would be copies of one measurement. The run checks the claim on one block of
    /// scenes at a second seed, and stops with an error where the two differ.
    fn deterministic(&self) -> bool {
        false
    }
}

/// What a planner may see of one scene at the current frame.
pub struct EgoView<'a> {
    scene: &'a Scene,
    slot: usize,
    frame: usize,
    history: &'a [EgoPose],
    route_shown: bool,
    agents: Option<&'a SimulatedAgents<'a>>,
}

impl<'a> EgoView<'a> {
    /// A view of `scene` (batch slot `slot`) at frame `frame`, with the simulated ego history
    /// `history` (frames 0…`frame`).
    pub fn new(scene: &'a Scene, slot: usize, frame: usize, history: &'a [EgoPose]) -> Self {
        debug_assert_eq!(history.len(), frame + 1);
        EgoView { scene, slot, frame, history, route_shown: true, agents: None }
    }
    /// The same view with the agents of a closed loop whose agents react (`--agents reactive`):
    /// its agent methods then show them as simulated, not as logged.
    pub fn with_agents(mut self, agents: Option<&'a SimulatedAgents<'a>>) -> Self {
        debug_assert!(agents.is_none_or(|a| a.now() == self.frame));
        self.agents = agents;
        self
    }
    /// The same view with the route and goal shown or hidden (`--route off`: the paper's input).
    pub fn with_route(mut self, shown: bool) -> Self {
        self.route_shown = shown;
        self
    }
    /// The route: the ordered lanes the logged ego drives through from its first frame to its
    /// last ([`scenarios::route`]); empty where the run hides it.
    pub fn route(&self) -> &[LaneId] {
        if self.route_shown {
            self.scene.route()
        } else {
            &[]
        }
    }
    /// The goal: the logged ego's last pose (position, heading, speed); `None` where the run
    /// hides the route.
    pub fn goal(&self) -> Option<EgoPose> {
        self.scene.frames.last().filter(|_| self.route_shown).map(|last| EgoPose::from(&last.ego))
    }
    /// Position of the scene in the batch given to [`Planner::reset`].
    pub fn slot(&self) -> usize {
        self.slot
    }
    /// Scene id.
    pub fn scene_id(&self) -> &str {
        &self.scene.id
    }
    /// Current frame index.
    pub fn frame_index(&self) -> usize {
        self.frame
    }
    /// Time step, s.
    pub fn dt_s(&self) -> f64 {
        self.scene.dt_s
    }
    /// The simulated ego now.
    pub fn ego(&self) -> &EgoPose {
        &self.history[self.frame]
    }
    /// The simulated ego at frames 0…now.
    pub fn ego_history(&self) -> &[EgoPose] {
        self.history
    }
    /// Ego footprint.
    pub fn ego_extent(&self) -> Extent {
        self.scene.ego_extent
    }
    /// Other agents now: as logged, or as simulated where they react ([`EgoView::with_agents`]).
    pub fn agents(&self) -> &[AgentState] {
        match self.agents {
            Some(a) => a.frame(self.frame),
            None => &self.scene.frames[self.frame].agents,
        }
    }
    /// Other agents at an earlier frame `k` (`None` for the future).
    pub fn agents_at(&self, k: usize) -> Option<&[AgentState]> {
        (k <= self.frame).then(|| match self.agents {
            Some(a) => a.frame(k),
            None => self.scene.frames[k].agents.as_slice(),
        })
    }
    /// The agents of an earlier frame `k` in columns ([`scenarios::columns`]; `None` for the
    /// future): the rows of [`EgoView::agents_at`], for queries that visit every row.
    pub fn agent_columns_at(&self, k: usize) -> Option<FrameColumns<'_>> {
        (k <= self.frame).then(|| match self.agents {
            Some(a) => a.frame_columns(k),
            None => self.scene.frame_columns(k),
        })
    }
    /// Traffic lights now.
    pub fn traffic_lights(&self) -> &[LaneLight] {
        &self.scene.frames[self.frame].traffic_lights
    }
    /// The map.
    pub fn map(&self) -> &Map {
        &self.scene.map
    }
}
