//! A plain multilayer perceptron of burn `Linear` layers (the actors' body).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};
use rand::Rng;

use crate::activation::Activation;
use crate::ensemble::uniform_init;
use crate::kernels::ensemble_op::{ensemble_affine_then, has_fused_affine};
use crate::take_weights::TakeWeights;

/// `Linear -> act -> ... -> Linear`, torch-`nn.Linear`-like init (U(+-1/sqrt(in))).
#[derive(Module, Debug)]
pub struct Mlp {
    /// Layers in order; no activation after the last.
    pub layers: Vec<Linear>,
    /// Nonlinearity between layers.
    #[module(skip)]
    pub activation: Activation,
}

impl TakeWeights for Mlp {
    fn take(&mut self) -> Self {
        Self {
            layers: std::mem::take(&mut self.layers),
            activation: self.activation,
        }
    }
}

impl Mlp {
    /// Layer widths `dims = [in, h1, ..., out]`, weights drawn from `rng`.
    pub fn new<R: Rng>(dims: &[usize], activation: Activation, rng: &mut R, device: &Device) -> Self {
        assert!(dims.len() >= 2, "an MLP needs input and output widths");
        let layers = dims
            .windows(2)
            .map(|w| Linear {
                weight: Param::from_tensor(uniform_init([w[0], w[1]], w[0], rng, device)),
                bias: Some(Param::from_tensor(uniform_init([w[1]], w[0], rng, device))),
            })
            .collect();
        Self { layers, activation }
    }

    /// `[..., in] -> [..., out]`. On devices with the fused affine operation every layer runs
    /// as a one-member fused affine map on the flattened rows (a hidden ReLU fused into it),
    /// which spares Flex's zero-fill + copy of each matmul output and the separate bias and
    /// ReLU passes.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        if !has_fused_affine(&x.device()) {
            return self.forward_linear(x);
        }
        let dims = x.dims();
        let rows = dims[..D - 1].iter().product();
        let last = self.layers.len() - 1;
        let mut h = x.reshape([1, rows, dims[D - 1]]);
        for (i, layer) in self.layers.iter().enumerate() {
            let [d_in, d_out] = layer.weight.dims();
            let bias = match &layer.bias {
                Some(b) => b.val().reshape([1, 1, d_out]),
                None => Tensor::zeros([1, 1, d_out], &h.device()),
            };
            let act = (i < last).then_some(self.activation);
            h = ensemble_affine_then(h, layer.weight.val().reshape([1, d_in, d_out]), bias, act);
        }
        let mut out = dims;
        out[D - 1] = h.dims()[2];
        h.reshape(out)
    }

    /// The same map through burn's own `Linear` layers: what devices without the fused
    /// operation run, and the plain-burn baseline of `bench ensemble`.
    pub fn forward_linear<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.through_layers(x, |layer, h| layer.forward(h))
    }

    /// `affine` for each layer, the activation between layers (not after the last).
    fn through_layers<const D: usize>(
        &self,
        mut h: Tensor<D>,
        affine: impl Fn(&Linear, Tensor<D>) -> Tensor<D>,
    ) -> Tensor<D> {
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            h = affine(layer, h);
            if i < last {
                h = self.activation.apply(h);
            }
        }
        h
    }
}
