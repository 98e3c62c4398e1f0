//! The learned layers of `bench perf` ([`harness::perf`]): `obs` builds the vectorized
//! observation of every active scene, every frame, as the learned planners do; `inference` also
//! runs the cpu profile's backbone over the batch. Both then return the zero control.

use harness::perf::{PerfLayer, PerfOptions, PerfReport, ZeroControl};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use scenarios::Scene;
use tch::{nn, Device};

use crate::model::{observation_tensors, Backbone};
use crate::observation::{ObsInput, ObservationBatch};
use crate::profile::{Method, Profile};

/// What a pass does beyond simulating.
enum Layer {
    Obs,
    /// The backbone, with the store that holds its weights (kept alive, never read).
    Inference {
        net: Box<Backbone>,
        _weights: nn::VarStore,
    },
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
        let inputs: Vec<ObsInput<'_>> = views.iter().map(ObsInput::from_view).collect();
        self.batch.rebuild(&inputs);
        match &self.layer {
            Layer::Obs => {
                std::hint::black_box(&self.batch);
            }
            Layer::Inference { net, .. } => {
                let (p, a, t) = observation_tensors(&self.batch, Device::Cpu);
                let _ = std::hint::black_box(tch::no_grad(|| net.forward(&p, &a, &t)));
            }
        }
        Ok(ZeroControl::plans(views))
    }
}

/// The planner of a learned layer (`obs`, `inference`); `None` for the harness's own.
pub fn workload(layer: PerfLayer) -> Option<Box<dyn Planner>> {
    let layer = match layer {
        PerfLayer::Sim | PerfLayer::Reactive => return None,
        PerfLayer::Obs => Layer::Obs,
        PerfLayer::Inference => {
            tch::manual_seed(0);
            let vs = nn::VarStore::new(Device::Cpu);
            let profile = Profile::named("cpu").expect("the cpu profile exists");
            let net = Backbone::new(&vs.root(), profile.backbone_for(Method::BcPerturb));
            Layer::Inference { net: Box::new(net), _weights: vs }
        }
    };
    Some(Box::new(Workload { layer, batch: ObservationBatch::default() }))
}

/// Every layer of `options`, the learned ones included.
pub fn measure(scenes: &[Scene], options: &PerfOptions) -> PerfReport {
    harness::perf::measure(scenes, options, &workload).expect("every layer has a workload here")
}
