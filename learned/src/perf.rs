//! `bench perf`: the closed loop's throughput on a fixed workload, split by what each layer adds.
//!
//! All scenes of the set are stepped in one lockstep batch by the harness's own `simulate`, three
//! times, with a planner that does ever more of a learned planner's work and then returns a zero
//! control (so every pass simulates the same poses); each layer's figure is the median of
//! repeated passes:
//! - `sim`: nothing — kinematics, then collisions and all metrics when the scenes are scored;
//! - `reactive`: the same with reactive agents (`--agents reactive`: every moving vehicle's IDM
//!   along its logged path, each frame, and the metrics against them);
//! - `obs`: plus the vectorized observation of every active scene, every frame;
//! - `inference`: plus the cpu profile's backbone forward pass over the batch.

use std::time::Instant;

use harness::kinematics::Action;
use harness::runner::{simulate, SimConfig};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use scenarios::Scene;
use serde::Serialize;
use tch::{nn, Device};

use crate::model::{observation_tensors, Backbone};
use crate::observation::{ObsInput, ObservationBatch};
use crate::profile::{Method, Profile};

/// A layer of the workload: what a pass does beyond stepping the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PerfLayer {
    /// Kinematics, collisions and metrics only.
    Sim,
    /// The same with reactive agents.
    Reactive,
    /// Plus observation building.
    Obs,
    /// Plus the cpu-profile backbone.
    Inference,
}

impl PerfLayer {
    /// Every layer, cheapest first.
    pub const ALL: [PerfLayer; 4] = [PerfLayer::Sim, PerfLayer::Reactive, PerfLayer::Obs, PerfLayer::Inference];

    /// The layer called `name` (`sim`, `reactive`, `obs` or `inference`).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "sim" => Some(PerfLayer::Sim),
            "reactive" => Some(PerfLayer::Reactive),
            "obs" => Some(PerfLayer::Obs),
            "inference" => Some(PerfLayer::Inference),
            _ => None,
        }
    }
}

/// What [`measure`] runs.
#[derive(Clone, Debug, PartialEq)]
pub struct PerfOptions {
    /// The layers measured; the others are reported as `None`.
    pub layers: Vec<PerfLayer>,
    /// Fewest passes per layer (each layer also runs for at least 2 s, and at most 50 passes
    /// unless `min_passes` asks for more). Many passes make a steady load for a profiler.
    pub min_passes: usize,
}

impl Default for PerfOptions {
    fn default() -> Self {
        PerfOptions { layers: PerfLayer::ALL.to_vec(), min_passes: 3 }
    }
}

/// Throughput of the four layers, in simulated scene-steps per second; `None` for a layer that
/// was not measured.
#[derive(Clone, Debug, Serialize)]
pub struct PerfReport {
    /// Scenes in the batch.
    pub scenes: usize,
    /// Scene-steps per pass (frames simulated after frame 0, summed over scenes).
    pub scene_steps: usize,
    /// Worker threads (rayon) and libtorch threads.
    pub threads: usize,
    /// Cores the machine offers.
    pub cores: usize,
    /// Simulation only: kinematics, collisions, metrics.
    pub sim_steps_per_s: Option<f64>,
    /// Simulation with reactive agents.
    pub reactive_steps_per_s: Option<f64>,
    /// Plus observation building.
    pub obs_steps_per_s: Option<f64>,
    /// Plus the cpu-profile backbone.
    pub inference_steps_per_s: Option<f64>,
    /// `sim_steps_per_s` per thread.
    pub sim_steps_per_s_per_thread: Option<f64>,
    /// `reactive_steps_per_s` per thread.
    pub reactive_steps_per_s_per_thread: Option<f64>,
    /// `obs_steps_per_s` per thread.
    pub obs_steps_per_s_per_thread: Option<f64>,
}

/// What a pass does beyond simulating.
enum Layer {
    Sim,
    Obs,
    Inference(Box<Backbone>),
}

struct Workload {
    layer: Layer,
    /// The observations, rebuilt in place each frame as the learned planners do.
    batch: ObservationBatch,
}

impl Planner for Workload {
    fn name(&self) -> &str {
        "perf"
    }
    fn reset(&mut self, _scenes: &[SceneInfo], _seed: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        match &self.layer {
            Layer::Sim => {}
            Layer::Obs => {
                let inputs: Vec<ObsInput<'_>> = views.iter().map(ObsInput::from_view).collect();
                self.batch.rebuild(&inputs);
                std::hint::black_box(&self.batch);
            }
            Layer::Inference(net) => {
                let inputs: Vec<ObsInput<'_>> = views.iter().map(ObsInput::from_view).collect();
                self.batch.rebuild(&inputs);
                let (p, a, t) = observation_tensors(&self.batch, Device::Cpu);
                let _ = std::hint::black_box(tch::no_grad(|| net.forward(&p, &a, &t)));
            }
        }
        Ok(vec![Plan::Action(Action { yaw_rate_radps: 0.0, accel_mps2: 0.0 }); views.len()])
    }
}

/// Measures the layers of `options` on `scenes` with the current rayon and libtorch thread
/// counts.
pub fn measure(scenes: &[Scene], options: &PerfOptions) -> PerfReport {
    let indexed: Vec<(usize, &Scene)> = scenes.iter().enumerate().collect();
    let steps: usize = scenes.iter().map(|s| s.frames.len().saturating_sub(1)).sum();
    // Each layer is repeated (at least 3 passes and 2 s) and the median pass is reported, so
    // that one pass's scheduling noise does not decide the figure.
    let most = options.min_passes.max(50);
    let rate = |layer: Layer, config: SimConfig| {
        let mut w = Workload { layer, batch: ObservationBatch::default() };
        let mut rates = Vec::new();
        let started = Instant::now();
        while rates.len() < options.min_passes.max(1) || (started.elapsed().as_secs_f64() < 2.0 && rates.len() < most) {
            let pass = Instant::now();
            let runs = simulate(&mut w, &indexed, 0, &config, |_| {});
            assert!(runs.iter().all(|r| r.error.is_none()), "the perf workload does not fail");
            rates.push(steps as f64 / pass.elapsed().as_secs_f64().max(1e-9));
        }
        rates.sort_by(f64::total_cmp);
        rates[rates.len() / 2]
    };
    let threads = rayon::current_num_threads();
    let wants = |l: PerfLayer| options.layers.contains(&l);
    let log = SimConfig::default();
    let sim = wants(PerfLayer::Sim).then(|| rate(Layer::Sim, log));
    let reactive = wants(PerfLayer::Reactive)
        .then(|| rate(Layer::Sim, SimConfig { agents: harness::agents::AgentMode::Reactive, ..log }));
    let obs = wants(PerfLayer::Obs).then(|| rate(Layer::Obs, log));
    let inference = wants(PerfLayer::Inference).then(|| {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let profile = Profile::named("cpu").expect("the cpu profile exists");
        let net = Backbone::new(&vs.root(), profile.backbone_for(Method::BcPerturb));
        rate(Layer::Inference(Box::new(net)), log)
    });
    PerfReport {
        scenes: scenes.len(),
        scene_steps: steps,
        threads,
        cores: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        sim_steps_per_s: sim,
        reactive_steps_per_s: reactive,
        obs_steps_per_s: obs,
        inference_steps_per_s: inference,
        sim_steps_per_s_per_thread: sim.map(|r| r / threads as f64),
        reactive_steps_per_s_per_thread: reactive.map(|r| r / threads as f64),
        obs_steps_per_s_per_thread: obs.map(|r| r / threads as f64),
    }
}
