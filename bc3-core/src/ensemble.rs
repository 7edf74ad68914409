//! The critic ensemble as ONE vmapped network: every layer holds the K members' weights stacked
//! (`[K, in, out]`) and runs all members in one batched matmul.

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;

use crate::activation::Activation;
use crate::kernels::ensemble_op::{ensemble_affine_cat_then, ensemble_affine_then};
use crate::take_weights::TakeWeights;

/// K independent affine maps in one module: `y[k] = x[k] @ weight[k] + bias[k]`.
#[derive(Module, Debug)]
pub struct EnsembleLinear {
    /// `[K, in, out]`.
    pub weight: Param<Tensor<3>>,
    /// `[K, 1, out]`.
    pub bias: Param<Tensor<3>>,
}

impl EnsembleLinear {
    /// K members, each initialised independently like a torch `nn.Linear`: weight and bias
    /// from U(-1/sqrt(in), 1/sqrt(in)), drawn from `rng` (the run's own seeded stream, not the
    /// device's global one, so that concurrent runs stay reproducible).
    pub fn new<R: Rng>(members: usize, d_in: usize, d_out: usize, rng: &mut R, device: &Device) -> Self {
        Self {
            weight: Param::from_tensor(uniform_init([members, d_in, d_out], d_in, rng, device)),
            bias: Param::from_tensor(uniform_init([members, 1, d_out], d_in, rng, device)),
        }
    }

    /// Builds the layer from given stacked weights `[K, in, out]` and biases `[K, 1, out]`.
    pub fn from_tensors(weight: Tensor<3>, bias: Tensor<3>) -> Self {
        let [k, _, out] = weight.dims();
        assert_eq!(bias.dims(), [k, 1, out], "bias must be [K, 1, out]");
        Self {
            weight: Param::from_tensor(weight),
            bias: Param::from_tensor(bias),
        }
    }

    /// Number of members K.
    pub fn members(&self) -> usize {
        self.weight.dims()[0]
    }

    /// Input width.
    pub fn d_in(&self) -> usize {
        self.weight.dims()[1]
    }

    /// Output width.
    pub fn d_out(&self) -> usize {
        self.weight.dims()[2]
    }

    /// Member k on `x[k]`: `[K, N, in] -> [K, N, out]`, one batched matmul.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.forward_then(x, None)
    }

    /// Every member on the same `x`: `[N, in] -> [K, N, out]`. The input is broadcast as
    /// `[1, N, in]` against the `[K, in, out]` weights, so it is never copied K times.
    pub fn forward_shared(&self, x: Tensor<2>) -> Tensor<3> {
        self.forward_then(x.unsqueeze::<3>(), None)
    }

    /// `act(x[k] @ weight[k] + bias[k])`, `x` `[K or 1, N, in] -> [K, N, out]`: a hidden layer
    /// with its nonlinearity (ReLU fused into the product on the CPU backends).
    pub fn forward_then(&self, x: Tensor<3>, act: Option<Activation>) -> Tensor<3> {
        ensemble_affine_then(x, self.weight.val(), self.bias.val(), act)
    }
}

/// A tensor of U(-1/sqrt(fan_in), 1/sqrt(fan_in)) values from `rng` (torch `nn.Linear` init).
pub fn uniform_init<const D: usize, R: Rng>(
    shape: [usize; D],
    fan_in: usize,
    rng: &mut R,
    device: &Device,
) -> Tensor<D> {
    let bound = 1.0 / (fan_in as f32).sqrt();
    let n = shape.iter().product();
    let values: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Shape of a critic ensemble: K Q-networks `(obs, act) -> R` with the same layer sizes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CriticEnsembleConfig {
    /// Number of members K (DDPG 1, SAC/TD3 2, BC3 5).
    pub members: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Hidden layer widths (paper: `[256, 256]`).
    pub hidden: Vec<usize>,
    /// Hidden nonlinearity (paper: ReLU).
    pub activation: Activation,
}

impl CriticEnsembleConfig {
    /// K critics with the paper's 2 x 256 ReLU layers.
    pub fn new(members: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            members,
            obs_dim,
            act_dim,
            hidden: vec![256, 256],
            activation: Activation::Relu,
        }
    }

    /// Sets the hidden widths.
    pub fn with_hidden(mut self, hidden: Vec<usize>) -> Self {
        self.hidden = hidden;
        self
    }

    /// Layer widths `[obs + act, hidden..., 1]`.
    fn widths(&self) -> Vec<usize> {
        let mut widths = vec![self.obs_dim + self.act_dim];
        widths.extend(&self.hidden);
        widths.push(1);
        widths
    }

    /// Initialises the ensemble on `device`, every member independently, from one `rng`.
    pub fn init<R: Rng>(&self, rng: &mut R, device: &Device) -> CriticEnsemble {
        assert!(self.members >= 1, "a critic ensemble needs at least one member");
        let layers = self
            .widths()
            .windows(2)
            .map(|w| EnsembleLinear::new(self.members, w[0], w[1], rng, device))
            .collect();
        CriticEnsemble {
            layers,
            activation: self.activation,
        }
    }

    /// Initialises member k from its own stream `rngs[k]` (what a run does, see
    /// [`crate::seeding`]): member k's weights do not depend on K or on the other members.
    pub fn init_per_member<R: Rng>(&self, rngs: &mut [R], device: &Device) -> CriticEnsemble {
        assert!(self.members >= 1, "a critic ensemble needs at least one member");
        assert_eq!(rngs.len(), self.members, "one stream per member");
        let layers = self
            .widths()
            .windows(2)
            .map(|w| {
                let (d_in, d_out) = (w[0], w[1]);
                let bound = 1.0 / (d_in as f32).sqrt();
                let mut weight = Vec::with_capacity(self.members * d_in * d_out);
                let mut bias = Vec::with_capacity(self.members * d_out);
                for rng in rngs.iter_mut() {
                    weight.extend((0..d_in * d_out).map(|_| rng.random_range(-bound..bound)));
                    bias.extend((0..d_out).map(|_| rng.random_range(-bound..bound)));
                }
                EnsembleLinear::from_tensors(
                    Tensor::from_data(TensorData::new(weight, [self.members, d_in, d_out]), device),
                    Tensor::from_data(TensorData::new(bias, [self.members, 1, d_out]), device),
                )
            })
            .collect();
        CriticEnsemble {
            layers,
            activation: self.activation,
        }
    }
}

/// K Q-networks `Q_k(s, a)` as one stacked-weight module.
#[derive(Module, Debug)]
pub struct CriticEnsemble {
    /// Input layer, hidden layers and the `[K, hidden, 1]` head.
    pub layers: Vec<EnsembleLinear>,
    /// Nonlinearity between layers.
    #[module(skip)]
    pub activation: Activation,
}

impl TakeWeights for CriticEnsemble {
    fn take(&mut self) -> Self {
        Self {
            layers: std::mem::take(&mut self.layers),
            activation: self.activation,
        }
    }
}

impl CriticEnsemble {
    /// Number of members K.
    pub fn members(&self) -> usize {
        self.layers[0].members()
    }

    /// Members `0..m` alone, on views of their stacked weights (no copy), untracked by autodiff:
    /// the frozen critics of an actor step whose rule reads only those
    /// ([`crate::Aggregate::members_read`]). Each member's products are the ones it gets inside
    /// the whole ensemble, so its outputs and input gradients are bit-identical to those.
    pub fn leading(&self, m: usize) -> CriticEnsemble {
        assert!((1..=self.members()).contains(&m), "{m} of {} members", self.members());
        let layers = self
            .layers
            .iter()
            .map(|l| EnsembleLinear::from_tensors(l.weight.val().narrow(0, 0, m), l.bias.val().narrow(0, 0, m)))
            .collect();
        CriticEnsemble {
            layers,
            activation: self.activation,
        }
        .no_grad()
    }

    /// The nonlinearity after layer `i`: the hidden one, none after the head.
    fn act_after(&self, i: usize) -> Option<Activation> {
        (i + 1 < self.layers.len()).then_some(self.activation)
    }

    /// Every layer on the input `[obs | act]`, given as its two blocks `obs [K or 1, N, obs_dim]`
    /// and `act [K or 1, N, act_dim]` (1: one batch shared by all members), returning `[K, N]`.
    /// The first layer keeps the blocks apart in its backward pass (see
    /// [`ensemble_affine_cat_then`]): the actor step needs the action's gradient alone.
    fn layers_on(&self, obs: Tensor<3>, act: Tensor<3>) -> Tensor<2> {
        let (first, rest) = self.layers.split_first().expect("an ensemble has an input layer");
        let mut h = ensemble_affine_cat_then(obs, act, first.weight.val(), first.bias.val(), self.act_after(0));
        for (i, layer) in rest.iter().enumerate() {
            h = layer.forward_then(h, self.act_after(i + 1));
        }
        h.squeeze_dim::<2>(2)
    }

    /// (a) Per-member batches: member k evaluates `(obs[k], act[k])`.
    /// obs `[K, N, obs_dim]`, act `[K, N, act_dim]` -> `[K, N]`.
    pub fn forward(&self, obs: Tensor<3>, act: Tensor<3>) -> Tensor<2> {
        self.layers_on(obs, act)
    }

    /// (b) One shared batch for all members.
    /// obs `[N, obs_dim]`, act `[N, act_dim]` -> `[K, N]`.
    pub fn forward_shared(&self, obs: Tensor<2>, act: Tensor<2>) -> Tensor<2> {
        self.layers_on(obs.unsqueeze::<3>(), act.unsqueeze::<3>())
    }

    /// (c) All K members on all K*N samples of K per-member batches (BC3's target: every target
    /// critic on every member's next states). obs `[B, N, obs_dim]`, act `[B, N, act_dim]` ->
    /// `[K, B, N]` (member, batch, sample).
    pub fn forward_all(&self, obs: Tensor<3>, act: Tensor<3>) -> Tensor<3> {
        let [b, n, od] = obs.dims();
        let ad = act.dims()[2];
        let q = self.layers_on(obs.reshape([1, b * n, od]), act.reshape([1, b * n, ad]));
        q.reshape([self.members(), b, n])
    }
}
