//! Policies: the tanh-squashed Gaussian of SAC/BC3 and the deterministic tanh policy of
//! TD3/DDPG, both scaled to the env's action bounds.

use burn::module::Module;
use burn::tensor::activation::softplus;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;

use crate::activation::Activation;
use crate::mlp::Mlp;
use crate::take_weights::TakeWeights;

/// log-std is clamped to this range (SAC's authors' and SB3's values).
pub const LOG_STD_MIN: f64 = -20.0;
/// Upper clamp of log-std.
pub const LOG_STD_MAX: f64 = 2.0;

/// Affine map from `[-1, 1]` to the action bounds: `a = scale * y + offset`.
#[derive(Module, Debug)]
pub struct ActionScaling {
    /// `(high - low) / 2`, `[act_dim]`.
    pub scale: Tensor<1>,
    /// `(high + low) / 2`, `[act_dim]`.
    pub offset: Tensor<1>,
}

impl ActionScaling {
    /// Scaling for finite bounds `low < high`.
    pub fn new(low: &[f64], high: &[f64], device: &Device) -> Self {
        let scale: Vec<f32> = low.iter().zip(high).map(|(l, h)| ((h - l) / 2.0) as f32).collect();
        let offset: Vec<f32> = low.iter().zip(high).map(|(l, h)| ((h + l) / 2.0) as f32).collect();
        let n = scale.len();
        Self {
            scale: Tensor::from_data(TensorData::new(scale, [n]), device),
            offset: Tensor::from_data(TensorData::new(offset, [n]), device),
        }
    }

    /// `[N, act_dim]` in `[-1, 1]` to the bounds.
    pub fn apply(&self, y: Tensor<2>) -> Tensor<2> {
        y * self.scale.clone().unsqueeze::<2>() + self.offset.clone().unsqueeze::<2>()
    }
}

/// What a policy network is built from: widths, action bounds and nonlinearity.
#[derive(Debug, Clone, Copy)]
pub struct PolicyShape<'a> {
    /// Observation width.
    pub obs_dim: usize,
    /// Hidden widths (paper: `[256, 256]`).
    pub hidden: &'a [usize],
    /// Lower action bounds, `[act_dim]`.
    pub low: &'a [f64],
    /// Upper action bounds, `[act_dim]`, each above its lower bound.
    pub high: &'a [f64],
    /// Nonlinearity between layers.
    pub activation: Activation,
}

impl PolicyShape<'_> {
    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.low.len()
    }

    /// An MLP `obs_dim -> hidden -> out_dim` (weights from `rng`) and the bound scaling.
    fn build<R: Rng>(&self, out_dim: usize, rng: &mut R, device: &Device) -> (Mlp, ActionScaling) {
        let mut dims = vec![self.obs_dim];
        dims.extend(self.hidden);
        dims.push(out_dim);
        let net = Mlp::new(&dims, self.activation, rng, device);
        (net, ActionScaling::new(self.low, self.high, device))
    }
}

/// A reparameterised sample of the squashed Gaussian.
#[derive(Debug, Clone)]
pub struct PolicySample {
    /// Action within the env's bounds, `[N, act_dim]`.
    pub action: Tensor<2>,
    /// log-density of the squashed action in `[-1, 1]^act_dim` (the authors' SAC and SB3
    /// convention; the constant Jacobian of the bound scaling is left out), `[N]`.
    pub log_prob: Tensor<1>,
}

/// SAC's policy: `u ~ N(mean(s), std(s))`, `a = scale * tanh(u) + offset`.
#[derive(Module, Debug)]
pub struct SquashedGaussianActor {
    /// obs -> hidden -> `2 * act_dim` (mean, log-std).
    pub net: Mlp,
    /// Maps `tanh(u)` to the bounds.
    pub scaling: ActionScaling,
}

impl TakeWeights for SquashedGaussianActor {
    fn take(&mut self) -> Self {
        Self {
            net: self.net.take(),
            scaling: self.scaling.clone(),
        }
    }
}

impl SquashedGaussianActor {
    /// The network of `shape`, its last layer `2 * act_dim` wide (mean, log-std).
    pub fn new<R: Rng>(shape: PolicyShape, rng: &mut R, device: &Device) -> Self {
        let (net, scaling) = shape.build(2 * shape.act_dim(), rng, device);
        Self { net, scaling }
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.scaling.scale.dims()[0]
    }

    /// `[N, obs_dim] -> (mean, log_std)`, each `[N, act_dim]`, log-std clamped to [-20, 2].
    pub fn distribution(&self, obs: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let out = self.net.forward(obs);
        let a = self.act_dim();
        let mut halves = out.split(a, 1).into_iter();
        let mean = halves.next().expect("mean half");
        let log_std = halves.next().expect("log-std half").clamp(LOG_STD_MIN, LOG_STD_MAX);
        (mean, log_std)
    }

    /// Reparameterised sample with standard-normal noise `eps` `[N, act_dim]` (drawn by the
    /// caller, so that its RNG stream is checkpointable): gradients flow through the action.
    pub fn sample(&self, obs: Tensor<2>, eps: Tensor<2>) -> PolicySample {
        let (mean, log_std) = self.distribution(obs);
        let u = mean + log_std.clone().exp() * eps.clone();
        let gauss = (eps.powi_scalar(2) * -0.5 - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln()).sum_dim(1);
        // log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), stable for large |u|.
        let squash = ((u.clone().neg() - softplus(u.clone() * -2.0, 1.0) + std::f64::consts::LN_2) * 2.0).sum_dim(1);
        PolicySample {
            action: self.scaling.apply(u.tanh()),
            log_prob: (gauss - squash).squeeze_dim::<1>(1),
        }
    }

    /// The deterministic action `scale * tanh(mean) + offset` (evaluation), `[N, act_dim]`.
    pub fn deterministic(&self, obs: Tensor<2>) -> Tensor<2> {
        let (mean, _) = self.distribution(obs);
        self.scaling.apply(mean.tanh())
    }
}

/// TD3/DDPG's policy: `a = scale * tanh(net(s)) + offset`.
#[derive(Module, Debug)]
pub struct DeterministicActor {
    /// obs -> hidden -> act_dim.
    pub net: Mlp,
    /// Maps `tanh` output to the bounds.
    pub scaling: ActionScaling,
}

impl TakeWeights for DeterministicActor {
    fn take(&mut self) -> Self {
        Self {
            net: self.net.take(),
            scaling: self.scaling.clone(),
        }
    }
}

impl DeterministicActor {
    /// The network of `shape`, its last layer `act_dim` wide.
    pub fn new<R: Rng>(shape: PolicyShape, rng: &mut R, device: &Device) -> Self {
        let (net, scaling) = shape.build(shape.act_dim(), rng, device);
        Self { net, scaling }
    }

    /// `[N, obs_dim] -> [N, act_dim]` within the bounds.
    pub fn forward(&self, obs: Tensor<2>) -> Tensor<2> {
        self.scaling.apply(self.net.forward(obs).tanh())
    }
}
