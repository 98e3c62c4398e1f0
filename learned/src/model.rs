//! The Urban Driver backbone (l5kit's `VectorizedModel`): a PointNet-style local subgraph per
//! polyline, then multi-head attention from the ego element over all elements, then an MLP head.
//!
//! Input tensors are those of [`crate::observation::ObservationBatch`], as
//! [`observation_tensors`] makes them: `points` `[B, 81, 20, 3]` f32 (ego frame, m and rad),
//! `avail` `[B, 81, 20]` f32 and `types` `[B, 81]` i64. The network standardises the features itself (l5kit's constants), so callers never do.
//! Sizes come from [`BackboneConfig`]; l5kit's are d = 256, 3 subgraph layers, 8 heads and a
//! 1024-wide head (see [`BackboneConfig::paper`]).

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::observation::{ELEMENTS, FEATURES, POINTS, TYPES};

/// Feature scales of the ego element (l5kit's `agent_std` of the ego: x, y, yaw).
const EGO_SCALE: [f32; 3] = [1.6919, 0.0365, 0.0218];
/// Feature scales of every other element (other agents and crosswalks).
const OTHER_SCALE: [f32; 3] = [33.2631, 21.3976, 1.5490];
/// Feature scales of lanes: l5kit's positions, and the speed limit in tens of m/s.
const LANE_SCALE: [f32; 3] = [33.2631, 21.3976, 10.0];

/// The per-step position scales of Urban Driver's trajectory head: the network predicts
/// (x / sx(t), y / sy(t), yaw), with sx and sy cubic in the step index t.
pub fn xy_scale(t: usize) -> (f64, f64) {
    let t = t as f64;
    (
        3.28e-5 * t.powi(3) - 0.0017684 * t * t + 1.8088969 * t + 2.211737,
        -5.67e-5 * t.powi(3) + 0.0052056 * t * t + 0.0138343 * t + 0.0588579,
    )
}

/// Sizes of the backbone and its head.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BackboneConfig {
    /// Width of every element embedding.
    pub d_model: i64,
    /// Local subgraph layers.
    pub subgraph_layers: i64,
    /// Attention heads (`d_model` must divide by it).
    pub heads: i64,
    /// Width of the two hidden layers of the output MLP.
    pub head_hidden: i64,
    /// Future poses predicted (x, y, yaw each).
    pub future_steps: i64,
    /// Whether the network sees the ego one frame ago (l5kit's `history_num_frames_ego` 1) or
    /// only the ego now (0: l5kit's "Open Loop Planner" row, which cannot copy its own speed).
    #[serde(default = "yes")]
    pub ego_history: bool,
}

fn yes() -> bool {
    true
}

impl BackboneConfig {
    /// Urban Driver's sizes (about 2.2 M parameters with 12 future steps).
    pub fn paper(future_steps: i64) -> Self {
        BackboneConfig {
            d_model: 256,
            subgraph_layers: 3,
            heads: 8,
            head_hidden: 1024,
            future_steps,
            ego_history: true,
        }
    }
}

/// One local subgraph layer: h = ReLU(LayerNorm(W x)); x ← Linear([h, maxpool(h)]).
struct SubgraphLayer {
    project: nn::Linear,
    norm: nn::LayerNorm,
    remap: nn::Linear,
}

/// The backbone and its trajectory head.
pub struct Backbone {
    /// Its sizes.
    pub config: BackboneConfig,
    input: nn::Linear,
    layers: Vec<SubgraphLayer>,
    types: nn::Embedding,
    query: nn::Linear,
    key: nn::Linear,
    value: nn::Linear,
    attention_out: nn::Linear,
    head: nn::Sequential,
    positional: Tensor,
    scale: Tensor,
    ego_mask: Tensor,
}

/// Sinusoidal embedding of the point index: PE[p, 2i] = sin(p·ω_i), PE[p, 2i+1] = cos(p·ω_i).
fn positional_embedding(points: i64, d: i64, device: Device) -> Tensor {
    let mut v = vec![0f32; (points * d) as usize];
    for p in 0..points {
        for i in 0..d / 2 {
            let w = (-(1e4f64.ln()) * (2 * i) as f64 / d as f64).exp();
            v[(p * d + 2 * i) as usize] = (p as f64 * w).sin() as f32;
            v[(p * d + 2 * i + 1) as usize] = (p as f64 * w).cos() as f32;
        }
    }
    Tensor::from_slice(&v).view([points, d]).to_device(device)
}

impl Backbone {
    /// A new backbone with its parameters under `vs`.
    pub fn new(vs: &nn::Path<'_>, config: BackboneConfig) -> Self {
        let d = config.d_model;
        assert!(d % config.heads == 0 && d % 2 == 0, "d_model must divide by the heads and by 2");
        let no_bias = nn::LinearConfig { bias: false, ..Default::default() };
        let layers = (0..config.subgraph_layers)
            .map(|i| {
                let p = vs / "subgraph" / i;
                SubgraphLayer {
                    project: nn::linear(&p / "project", d, d, no_bias),
                    norm: nn::layer_norm(&p / "norm", vec![d], Default::default()),
                    remap: nn::linear(&p / "remap", 2 * d, d, Default::default()),
                }
            })
            .collect();
        let h = config.head_hidden;
        let head = nn::seq()
            .add(nn::linear(vs / "head" / 0, d, h, Default::default()))
            .add_fn(|x| x.relu())
            .add(nn::linear(vs / "head" / 1, h, h, Default::default()))
            .add_fn(|x| x.relu())
            .add(nn::linear(vs / "head" / 2, h, config.future_steps * 3, Default::default()));
        let mut scale = vec![0f32; ELEMENTS * FEATURES];
        for e in 0..ELEMENTS {
            let lane = (crate::observation::FIRST_LANE..crate::observation::FIRST_CROSSWALK).contains(&e);
            let s = if e == 0 {
                EGO_SCALE
            } else if lane {
                LANE_SCALE
            } else {
                OTHER_SCALE
            };
            scale[e * FEATURES..(e + 1) * FEATURES].copy_from_slice(&s);
        }
        Backbone {
            config,
            input: nn::linear(vs / "input", FEATURES as i64, d, Default::default()),
            layers,
            types: nn::embedding(vs / "types", TYPES, d, Default::default()),
            query: nn::linear(vs / "attention" / "query", d, d, Default::default()),
            key: nn::linear(vs / "attention" / "key", d, d, Default::default()),
            value: nn::linear(vs / "attention" / "value", d, d, Default::default()),
            attention_out: nn::linear(vs / "attention" / "out", d, d, Default::default()),
            head,
            positional: positional_embedding(POINTS as i64, d, vs.device()),
            scale: Tensor::from_slice(&scale).view([1, ELEMENTS as i64, 1, FEATURES as i64]).to_device(vs.device()),
            ego_mask: {
                let mut m = vec![1f32; ELEMENTS * POINTS];
                m[1..POINTS].fill(0.0);
                Tensor::from_slice(&m).view([1, ELEMENTS as i64, POINTS as i64]).to_device(vs.device())
            },
        }
    }

    /// The attended ego feature `[B, d_model]`: what every head (trajectory, actor, critic) reads.
    ///
    /// The local subgraph runs on the points that exist only (about a fifth of the 1,620 slots
    /// of an observation: agents use 4, the ego 1–2), flattened into one `[N, d]` tensor, with
    /// the max over each element's points taken by a scatter into `[B·E, d]`. The concatenation
    /// `[h, maxpool(h)]` of each layer is replaced by the equivalent split linear map
    /// `W_h·h + W_p·maxpool(h) + b` (the same weights), so the pooled half is mapped once per
    /// element instead of once per point. [`Backbone::features_dense`] is the plain computation
    /// over every slot; the two agree to rounding (`learned/tests/backbone_packed.rs`).
    pub fn features(&self, points: &Tensor, avail: &Tensor, types: &Tensor) -> Tensor {
        let d = self.config.d_model;
        let avail = self.visible(avail);
        let invalid_element = Self::invalid_elements(&avail);

        // Every existing point of the batch, by its flat index into [B, E, P] (ascending).
        let index = avail.reshape([-1]).gt(0.5).nonzero().squeeze_dim(1); // [N]
        let element_of = index.floor_divide_scalar(POINTS as i64); // [N], into B·E
        let point_of = index.remainder(POINTS as i64); // [N], the point's slot (its position)
                                                       // [B·E, d] zeros; shapes come from the input, so a traced module takes any batch.
        let zeros = Tensor::zeros_like(&avail.narrow(2, 0, 1)).reshape([-1, 1]).repeat([1, d]);
        // The max over each element's points; an element with none keeps 0 (as the dense
        // pass's fill of invalid elements).
        let element_max = |v: &Tensor| zeros.index_reduce(0, &element_of, v, "amax", false);

        let scaled = (points / &self.scale).reshape([-1, FEATURES as i64]).index_select(0, &index);
        let mut x = self.input.forward(&scaled) + self.positional.index_select(0, &point_of);
        for layer in &self.layers {
            let h = layer.norm.forward(&layer.project.forward(&x)).relu();
            let pooled = element_max(&h); // [B·E, d]
            let w = &layer.remap.ws; // [d, 2d]: the point half, then the pooled half
            let pooled = pooled.linear(&w.narrow(1, d, d), layer.remap.bs.as_ref());
            x = h.linear::<Tensor>(&w.narrow(1, 0, d), None) + pooled.index_select(0, &element_of);
        }
        let element = element_max(&x).view([-1, ELEMENTS as i64, d]);
        self.attend(element, &invalid_element, types)
    }

    /// [`Backbone::features`] computed over every point slot of every element, present or not,
    /// with the concatenation of l5kit's subgraph: the reference the packed pass is held to, and
    /// the "before" of the backbone benchmark.
    pub fn features_dense(&self, points: &Tensor, avail: &Tensor, types: &Tensor) -> Tensor {
        let avail = self.visible(avail);
        let invalid_element = Self::invalid_elements(&avail);
        // [B, E, P, 1]: 0 at the points that exist, −∞ at the others. Adding it masks a
        // [B, E, P, d] tensor for the max over points as a fill of −∞ at the missing points
        // does (x + 0 = x but for the sign of a zero, finite x − ∞ = −∞), in one vectorised add.
        let point_bias = Tensor::zeros_like(&avail).masked_fill(&avail.lt(0.5), f64::NEG_INFINITY).unsqueeze(-1);
        let invalid_element4 = invalid_element.unsqueeze(-1).unsqueeze(-1); // [B, E, 1, 1]

        let mut x = self.input.forward(&(points / &self.scale)) + &self.positional;
        for layer in &self.layers {
            let h = layer.norm.forward(&layer.project.forward(&x)).relu();
            let pooled = (&h + &point_bias).amax(&[2i64][..], true).masked_fill(&invalid_element4, 0.0);
            let pooled = pooled.expand_as(&h);
            x = layer.remap.forward(&Tensor::cat(&[h, pooled], -1));
        }
        let element = (x + &point_bias).amax(&[2i64][..], false).masked_fill(&invalid_element.unsqueeze(-1), 0.0);
        self.attend(element, &invalid_element, types)
    }

    /// The availability the network uses: without ego history, every ego point but the current
    /// one is masked out.
    fn visible(&self, avail: &Tensor) -> Tensor {
        if self.config.ego_history {
            avail.shallow_clone()
        } else {
            avail * &self.ego_mask
        }
    }

    /// `[B, E]` bool: the elements with no point (the ego element always counts as present).
    fn invalid_elements(avail: &Tensor) -> Tensor {
        let element_valid = avail.gt(0.5).any_dim(-1, false); // [B, E]
        let _ = element_valid.narrow(1, 0, 1).fill_(1);
        element_valid.logical_not()
    }

    /// The global graph on element features `[B, E, d]`: normalisation, then attention from the
    /// ego element over the present elements.
    fn attend(&self, element: Tensor, invalid_element: &Tensor, types: &Tensor) -> Tensor {
        let d = self.config.d_model;
        // F.normalize(·)·√d; all-zero (invalid) elements stay zero.
        let norm = element.norm_scalaropt_dim(2, &[-1i64][..], true).clamp_min(1e-12);
        let element = element / norm * (d as f64).sqrt();

        // Shapes use -1 for the batch, so a traced module (TorchScript export) takes any batch.
        let heads = self.config.heads;
        let dh = d / heads;
        let ego = element.narrow(1, 0, 1); // [B, 1, d]
        let q = self.query.forward(&ego).view([-1, 1, heads, dh]).transpose(1, 2);
        let k = self
            .key
            .forward(&(&element + self.types.forward(types)))
            .view([-1, ELEMENTS as i64, heads, dh])
            .transpose(1, 2);
        let v = self.value.forward(&element).view([-1, ELEMENTS as i64, heads, dh]).transpose(1, 2);
        let scores = q.matmul(&k.transpose(-2, -1)) / (dh as f64).sqrt(); // [B, H, 1, E]
        let scores = scores.masked_fill(&invalid_element.view([-1, 1, 1, ELEMENTS as i64]), f64::NEG_INFINITY);
        let attended = scores.softmax(-1, Kind::Float).matmul(&v); // [B, H, 1, dh]
        self.attention_out.forward(&attended.transpose(1, 2).reshape([-1, d]))
    }

    /// The raw head output `[B, future_steps, 3]`: normalised x, y and yaw per future step.
    pub fn forward(&self, points: &Tensor, avail: &Tensor, types: &Tensor) -> Tensor {
        self.head_output(&self.features(points, avail, types))
    }

    /// The trajectory head on features from [`Backbone::features`]: `[B, future_steps, 3]`.
    /// The RL planners read the features and BC-perturb's plan from one pass of the backbone.
    pub fn head_output(&self, features: &Tensor) -> Tensor {
        self.head.forward(features).view([-1, self.config.future_steps, 3])
    }
}

/// The tensor `[T, 2]` of Urban Driver's position scales for the first `steps` steps.
pub fn xy_scales(steps: usize, device: Device) -> Tensor {
    let v: Vec<f32> = (0..steps)
        .flat_map(|t| {
            let (sx, sy) = xy_scale(t);
            [sx as f32, sy as f32]
        })
        .collect();
    Tensor::from_slice(&v).view([steps as i64, 2]).to_device(device)
}

/// The observation batch as tensors on `device`: points (f32), avail (f32 0 or 1) and types
/// (i64). The batch holds avail and types as bytes; they travel as bytes and are widened on
/// `device`, so the values are the same and a GPU receives a quarter of the bytes.
pub fn observation_tensors(b: &crate::observation::ObservationBatch, device: Device) -> (Tensor, Tensor, Tensor) {
    let n = b.len as i64;
    (
        Tensor::from_slice(&b.points).view([n, ELEMENTS as i64, POINTS as i64, FEATURES as i64]).to_device(device),
        Tensor::from_slice(&b.avail).view([n, ELEMENTS as i64, POINTS as i64]).to_device(device).to_kind(Kind::Float),
        Tensor::from_slice(&b.types).view([n, ELEMENTS as i64]).to_device(device).to_kind(Kind::Int64),
    )
}

/// Moves every parameter of `target` toward `online` (same names): t ← ρ·t + (1 − ρ)·o (SAC's
/// target networks, and the imitation trainers' moving average of their weights).
pub fn polyak(target: &tch::nn::VarStore, online: &tch::nn::VarStore, rho: f64) {
    let from = online.variables();
    tch::no_grad(|| {
        for (name, mut t) in target.variables() {
            let o = &from[&name];
            t.copy_(&(&t * rho + o * (1.0 - rho)));
        }
    });
}

/// A network of `config` in a store of its own, holding a copy of the weights in `vs`.
pub fn copy_weights(
    config: BackboneConfig,
    vs: &tch::nn::VarStore,
) -> Result<(tch::nn::VarStore, Backbone), tch::TchError> {
    let mut own = tch::nn::VarStore::new(vs.device());
    let net = Backbone::new(&own.root(), config);
    own.copy(vs)?;
    Ok((own, net))
}
