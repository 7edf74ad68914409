//! A plain multilayer perceptron of burn `Linear` layers (the actors' body).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};
use rand::Rng;

use crate::activation::Activation;
use crate::ensemble::uniform_init;

/// `Linear -> act -> ... -> Linear`, torch-`nn.Linear`-like init (U(+-1/sqrt(in))).
#[derive(Module, Debug)]
pub struct Mlp {
    /// Layers in order; no activation after the last.
    pub layers: Vec<Linear>,
    /// Nonlinearity between layers.
    #[module(skip)]
    pub activation: Activation,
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

    /// `[..., in] -> [..., out]`.
    pub fn forward<const D: usize>(&self, mut x: Tensor<D>) -> Tensor<D> {
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = self.activation.apply(x);
            }
        }
        x
    }
}
