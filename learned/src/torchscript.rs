//! `torchscript:PATH`: a TorchScript module as a planner, the way l5kit runs exported models.
//!
//! The module's `forward(points, avail, types)` receives the observation of
//! [`crate::observation`] for the whole lockstep batch:
//!
//! | name | shape | dtype | meaning |
//! |---|---|---|---|
//! | `points` | `[B, 81, 20, 3]` | float32 | x, y (m) in the ego frame; third: yaw (rad) of the ego and agents, speed limit (m/s, 0 unknown) of lanes, 0 for crosswalks |
//! | `avail` | `[B, 81, 20]` | float32 | 1 where a point exists |
//! | `types` | `[B, 81]` | int64 | element type (0 ego, 1–4 agents, 5–9 lanes by light, 10 crosswalk, 11 stop-sign lane, 12 yield lane; a lane of the route + 8, where the run shows the route) |
//!
//! It returns future poses in the ego frame, in one of three forms: a tensor `[B, T, 3]` of
//! (x m, y m, yaw rad); or, like l5kit's vectorized models, a dict with `positions` `[B, T, 2]`
//! and `yaws` `[B, T, 1]`; or a tuple `(positions, yaws)`. The first pose is executed through the
//! inverse dynamics, as for every trajectory planner. [`export`] writes a checkpoint in the
//! first form (a traced module has a single output).

use std::path::PathBuf;

use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use tch::{CModule, Device, IValue, Tensor};

use crate::decode::{bc_execution, decode_open_loop_with, decode_unroll_step, trajectories};
use crate::model::observation_tensors;
use crate::observation::{ObsInput, ObservationBatch};

/// The registry prefix.
pub const PREFIX: &str = "torchscript:";

/// A planner backed by a TorchScript file.
pub struct TorchScriptPlanner {
    name: String,
    module: CModule,
    device: Device,
}

impl TorchScriptPlanner {
    /// Loads the module at `path` onto `device`; `name` is the registry name (`torchscript:PATH`).
    pub fn load(name: &str, path: PathBuf, device: Device) -> Result<Self, PlannerError> {
        let mut module = CModule::load_on_device(&path, device).map_err(|e| PlannerError::Unavailable {
            name: name.into(),
            reason: format!("{}: cannot load TorchScript: {e}", path.display()),
        })?;
        module.set_eval();
        Ok(TorchScriptPlanner { name: name.into(), module, device })
    }

    fn fail(&self, reason: impl std::fmt::Display) -> PlannerError {
        PlannerError::Failed { name: self.name.clone(), reason: reason.to_string() }
    }
}

fn as_tensor(v: &IValue, what: &str) -> Result<Tensor, String> {
    match v {
        IValue::Tensor(t) => Ok(t.shallow_clone()),
        _ => Err(format!("`{what}` is not a tensor")),
    }
}

/// The (positions, yaws) of a module's output.
fn positions_and_yaws(out: &IValue) -> Result<(Tensor, Tensor), String> {
    match out {
        IValue::Tensor(t) if t.dim() == 3 && t.size()[2] == 3 => Ok((t.narrow(2, 0, 2), t.narrow(2, 2, 1))),
        IValue::Tensor(t) => Err(format!("a single output must be [B, T, 3], got {:?}", t.size())),
        IValue::Tuple(items) | IValue::GenericList(items) if items.len() == 2 => {
            Ok((as_tensor(&items[0], "positions")?, as_tensor(&items[1], "yaws")?))
        }
        IValue::GenericDict(entries) => {
            let get = |key: &str| {
                entries
                    .iter()
                    .find(|(k, _)| matches!(k, IValue::String(s) if s == key))
                    .map(|(_, v)| as_tensor(v, key))
                    .unwrap_or_else(|| Err(format!("the output dict has no `{key}`")))
            };
            Ok((get("positions")?, get("yaws")?))
        }
        _ => Err("the module must return [B, T, 3], (positions, yaws), or a dict with `positions` and `yaws`".into()),
    }
}

impl Planner for TorchScriptPlanner {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, _scenes: &[SceneInfo], _seed: u64) -> Result<(), PlannerError> {
        Ok(())
    }

    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        let inputs: Vec<ObsInput<'_>> = views.iter().map(ObsInput::from_view).collect();
        let obs = ObservationBatch::build(&inputs);
        let (p, a, t) = observation_tensors(&obs, self.device);
        let out = tch::no_grad(|| self.module.forward_is(&[IValue::Tensor(p), IValue::Tensor(a), IValue::Tensor(t)]))
            .map_err(|e| self.fail(format!("forward: {e}")))?;
        let (pos, yaw) = positions_and_yaws(&out).map_err(|e| self.fail(e))?;
        let (ps, ys) = (pos.size(), yaw.size());
        let b = views.len() as i64;
        if ps.len() != 3 || ps[0] != b || ps[2] != 2 || ys.len() != 3 || ys[0] != b || ys[1] != ps[1] || ys[2] != 1 {
            return Err(
                self.fail(format!("expected positions [{b}, T, 2] and yaws [{b}, T, 1], got {ps:?} and {ys:?}"))
            );
        }
        let decoded = Tensor::cat(&[pos.to_kind(tch::Kind::Float), yaw.to_kind(tch::Kind::Float)], 2);
        trajectories(&decoded).map_err(|e| self.fail(e))
    }
}

/// Writes `net` (a checkpoint of `method`) as a TorchScript module with the interface above, by
/// tracing it; `torchscript:PATH` then plans exactly as the checkpoint does. The batch size stays
/// free: every shape in the network is written with −1 for the batch.
pub fn export(
    net: &crate::model::Backbone,
    method: crate::Method,
    path: &std::path::Path,
) -> Result<(), crate::TrainError> {
    let mut example = ObservationBatch::zeros(2);
    for i in 0..2 {
        example.avail[i * crate::observation::ELEMENTS * crate::observation::POINTS] = 1;
    }
    let (p, a, t) = observation_tensors(&example, Device::Cpu);
    let scales = crate::model::xy_scales(net.config.future_steps as usize, Device::Cpu);
    let mut f = |inputs: &[Tensor]| {
        let out = net.forward(&inputs[0], &inputs[1], &inputs[2]);
        let decoded = match method {
            crate::Method::BcPerturb => bc_execution(&decode_open_loop_with(&out, &scales)),
            crate::Method::Bptt => decode_unroll_step(&out),
            rl => unreachable!("{} is not exported (an RL planner outputs controls)", rl.name()),
        };
        vec![decoded]
    };
    let module = tch::no_grad(|| CModule::create_by_tracing("bench_planner", "forward", &[p, a, t], &mut f))
        .map_err(|e| crate::TrainError::Torch(format!("tracing: {e}")))?;
    module.save(path).map_err(|e| crate::TrainError::Torch(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    fn poses(b: i64, t: i64) -> (Tensor, Tensor) {
        let all = Tensor::arange(b * t * 3, (Kind::Float, Device::Cpu)).view([b, t, 3]);
        (all.narrow(2, 0, 2), all.narrow(2, 2, 1))
    }

    #[test]
    fn the_three_output_forms_give_the_same_poses() {
        let (p, y) = poses(2, 4);
        let single = IValue::Tensor(Tensor::cat(&[p.shallow_clone(), y.shallow_clone()], 2));
        let tuple = IValue::Tuple(vec![IValue::Tensor(p.shallow_clone()), IValue::Tensor(y.shallow_clone())]);
        let dict = IValue::GenericDict(vec![
            (IValue::String("yaws".into()), IValue::Tensor(y.shallow_clone())),
            (IValue::String("positions".into()), IValue::Tensor(p.shallow_clone())),
        ]);
        for out in [single, tuple, dict] {
            let (pp, yy) = positions_and_yaws(&out).unwrap();
            assert!(pp.equal(&p) && yy.equal(&y));
        }
    }

    #[test]
    fn malformed_outputs_are_named() {
        let (p, _) = poses(2, 4);
        let e = positions_and_yaws(&IValue::Tensor(p.shallow_clone())).unwrap_err();
        assert!(e.contains("[B, T, 3]") && e.contains("[2, 4, 2]"), "{e}");
        let dict = IValue::GenericDict(vec![(IValue::String("positions".into()), IValue::Tensor(p))]);
        assert!(positions_and_yaws(&dict).unwrap_err().contains("no `yaws`"));
        assert!(positions_and_yaws(&IValue::Int(3)).unwrap_err().contains("must return"));
    }
}
