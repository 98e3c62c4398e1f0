//! `bench perf`: the closed loop's throughput on a fixed workload, split by what each layer adds.
//!
//! All scenes of the set are stepped in one lockstep batch by [`simulate`], repeatedly, with a
//! planner that does ever more of a learned planner's work and then returns a zero control (so
//! every pass simulates the same poses); each layer's figure is the median of its passes:
//! - `sim`: nothing — kinematics, then collisions and all metrics when the scenes are scored;
//! - `reactive`: the same with reactive agents (`--agents reactive`: every moving vehicle's IDM
//!   along its logged path, each frame, and the metrics against them);
//! - `obs`: plus the vectorized observation of every active scene, every frame;
//! - `inference`: plus the cpu profile's backbone forward pass over the batch.
//!
//! The first two are this crate's; the workloads of the last two come from crate `learned`
//! (`learned::perf`), through the `workload` argument of [`measure`]. For the first two the
//! lockstep (the simulator stepping the ego and the agents) is also timed alone, without the
//! scoring after it: the metrics cost more than the stepping, and the two are told apart.

use std::time::Instant;

use scenarios::Scene;
use serde::Serialize;

use crate::agents::AgentMode;
use crate::kinematics::Action;
use crate::runner::{step_lockstep, SimConfig};
use crate::{EgoView, Plan, Planner, PlannerError, SceneInfo};

/// A layer of the workload: what a pass does beyond stepping the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PerfLayer {
    /// Kinematics, collisions and metrics only.
    Sim,
    /// The same with reactive agents.
    Reactive,
    /// Plus observation building (crate `learned`).
    Obs,
    /// Plus the cpu-profile backbone (crate `learned`).
    Inference,
}

impl PerfLayer {
    /// Every layer, cheapest first.
    pub const ALL: [PerfLayer; 4] = [PerfLayer::Sim, PerfLayer::Reactive, PerfLayer::Obs, PerfLayer::Inference];

    /// The layer's name: `sim`, `reactive`, `obs` or `inference`.
    pub fn name(self) -> &'static str {
        match self {
            PerfLayer::Sim => "sim",
            PerfLayer::Reactive => "reactive",
            PerfLayer::Obs => "obs",
            PerfLayer::Inference => "inference",
        }
    }

    /// The layer called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        PerfLayer::ALL.into_iter().find(|l| l.name() == name)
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
    /// The `sim` layer's lockstep alone (kinematics, the ego stepped; no scoring).
    pub sim_lockstep_steps_per_s: Option<f64>,
    /// The `reactive` layer's lockstep alone (the ego and the reactive agents stepped; no scoring).
    pub reactive_lockstep_steps_per_s: Option<f64>,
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

/// A layer that this build cannot measure.
#[derive(Debug, thiserror::Error)]
#[error("the perf layer `{}` needs the learned planners (the `learned` feature)", .0.name())]
pub struct Unavailable(pub PerfLayer);

/// The zero control, every frame: the planner of the `sim` and `reactive` layers, and what every
/// workload returns after its work.
#[derive(Clone, Copy, Debug, Default)]
pub struct ZeroControl;

impl ZeroControl {
    /// A zero control for each view.
    pub fn plans(views: &[EgoView<'_>]) -> Vec<Plan> {
        vec![Plan::Action(Action { yaw_rate_radps: 0.0, accel_mps2: 0.0 }); views.len()]
    }
}

impl Planner for ZeroControl {
    fn name(&self) -> &str {
        "perf"
    }
    fn reset(&mut self, _scenes: &[SceneInfo], _seed: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Ok(ZeroControl::plans(views))
    }
}

/// Measures the layers of `options` on `scenes` with the current rayon (and libtorch) thread
/// counts. `workload` gives the planner of the `obs` and `inference` layers, or `None` where this
/// build has none: asking for such a layer is then an error.
pub fn measure(
    scenes: &[Scene],
    options: &PerfOptions,
    workload: &dyn Fn(PerfLayer) -> Option<Box<dyn Planner>>,
) -> Result<PerfReport, Unavailable> {
    let indexed: Vec<(usize, &Scene)> = scenes.iter().enumerate().collect();
    let steps: usize = scenes.iter().map(|s| s.frames.len().saturating_sub(1)).sum();
    // Each layer is repeated (at least 3 passes and 2 s) and the median pass is reported, so
    // that one pass's scheduling noise does not decide the figure. A pass is the lockstep, timed
    // on its own, then the scoring; the whole pass and its lockstep get a median each.
    let most = options.min_passes.max(50);
    let rate = |planner: &mut dyn Planner, config: SimConfig| {
        let (mut whole, mut lockstep) = (Vec::new(), Vec::new());
        let started = Instant::now();
        while whole.len() < options.min_passes.max(1) || (started.elapsed().as_secs_f64() < 2.0 && whole.len() < most) {
            let pass = Instant::now();
            let stepped = step_lockstep(planner, &indexed, 0, &config, |_| {});
            let stepping = pass.elapsed();
            let runs = stepped.score();
            let all = pass.elapsed();
            assert!(runs.iter().all(|r| r.error.is_none()), "the perf workload does not fail");
            whole.push(steps as f64 / all.as_secs_f64().max(1e-9));
            lockstep.push(steps as f64 / stepping.as_secs_f64().max(1e-9));
        }
        (median(whole), median(lockstep))
    };
    let log = SimConfig::default();
    // Per layer: (whole pass, lockstep alone).
    let mut measured = [None; 4];
    for (k, layer) in PerfLayer::ALL.into_iter().enumerate() {
        if !options.layers.contains(&layer) {
            continue;
        }
        measured[k] = Some(match layer {
            PerfLayer::Sim => rate(&mut ZeroControl, log),
            PerfLayer::Reactive => rate(&mut ZeroControl, SimConfig { agents: AgentMode::Reactive, ..log }),
            PerfLayer::Obs | PerfLayer::Inference => rate(workload(layer).ok_or(Unavailable(layer))?.as_mut(), log),
        });
    }
    let [sim_pass, reactive_pass, obs_pass, inference_pass] = measured;
    let whole = |pass: Option<(f64, f64)>| pass.map(|(whole, _)| whole);
    let (sim, reactive, obs) = (whole(sim_pass), whole(reactive_pass), whole(obs_pass));
    let threads = rayon::current_num_threads();
    Ok(PerfReport {
        scenes: scenes.len(),
        scene_steps: steps,
        threads,
        cores: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        sim_steps_per_s: sim,
        reactive_steps_per_s: reactive,
        sim_lockstep_steps_per_s: sim_pass.map(|(_, lockstep)| lockstep),
        reactive_lockstep_steps_per_s: reactive_pass.map(|(_, lockstep)| lockstep),
        obs_steps_per_s: obs,
        inference_steps_per_s: whole(inference_pass),
        sim_steps_per_s_per_thread: sim.map(|r| r / threads as f64),
        reactive_steps_per_s_per_thread: reactive.map(|r| r / threads as f64),
        obs_steps_per_s_per_thread: obs.map(|r| r / threads as f64),
    })
}

/// The median of `rates` (the upper one of an even count).
fn median(mut rates: Vec<f64>) -> f64 {
    rates.sort_by(f64::total_cmp);
    rates[rates.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layers_round_trip_their_names() {
        for l in PerfLayer::ALL {
            assert_eq!(PerfLayer::from_name(l.name()), Some(l));
        }
        assert_eq!(PerfLayer::from_name("gpu"), None);
    }

    #[test]
    fn a_layer_without_a_workload_is_refused_and_the_others_measured() {
        let scene = scenarios::generated::generate(scenarios::generated::Split::Heldout, 0).unwrap();
        let scenes = std::slice::from_ref(&scene);
        let options = PerfOptions { layers: vec![PerfLayer::Sim], min_passes: 1 };
        let r = measure(scenes, &options, &|_| None).unwrap();
        assert!(r.sim_steps_per_s.is_some_and(|v| v > 0.0) && r.reactive_steps_per_s.is_none());
        // The lockstep is part of every pass, so its median rate is at least the whole pass's.
        assert!(r.sim_lockstep_steps_per_s.is_some_and(|v| v >= r.sim_steps_per_s.unwrap()));
        assert!(r.reactive_lockstep_steps_per_s.is_none());
        assert_eq!(r.scene_steps, scene.frames.len() - 1);
        let options = PerfOptions { layers: vec![PerfLayer::Obs], min_passes: 1 };
        assert!(measure(scenes, &options, &|_| None).unwrap_err().to_string().contains("`obs`"));
    }
}
