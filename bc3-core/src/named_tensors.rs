//! A module's float parameters by their path (`layers.0.weight`), as plain `f32` arrays, for
//! exporting networks to other frameworks (`bc3-bench export` writes them as safetensors).

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;

/// One parameter: its dotted path inside the module, its shape and its values (row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    /// `prefix.path.to.param`, e.g. `actor.layers.0.weight`.
    pub name: String,
    /// Dimensions, e.g. `[in, out]` for a burn `Linear` weight (`y = x @ W + b`).
    pub shape: Vec<usize>,
    /// Values in row-major order.
    pub data: Vec<f32>,
}

/// Walks the module tree, keeping the current path.
struct Collect {
    prefix: String,
    path: Vec<String>,
    out: Vec<NamedTensor>,
}

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_owned());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().without_autodiff();
        let mut name = self.prefix.clone();
        for part in &self.path {
            name.push('.');
            name.push_str(part);
        }
        self.out.push(NamedTensor {
            name,
            shape: t.dims().to_vec(),
            data: t.into_data().iter::<f32>().collect(),
        });
    }
}

/// Every float parameter of `module`, named `prefix.<path>`, in visit order.
pub fn named_tensors<M: Module>(prefix: &str, module: &M) -> Vec<NamedTensor> {
    let mut c = Collect {
        prefix: prefix.to_owned(),
        path: Vec::new(),
        out: Vec::new(),
    };
    module.visit(&mut c);
    c.out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Activation, device_by_name, mlp::Mlp};

    #[test]
    fn paths_shapes_and_values_are_the_modules() {
        let device = device_by_name("flex").unwrap();
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let net = Mlp::new(&[3, 4, 2], Activation::Relu, &mut rng, &device);
        let named = named_tensors("actor", &net);
        let names: Vec<&str> = named.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "actor.layers.0.weight",
                "actor.layers.0.bias",
                "actor.layers.1.weight",
                "actor.layers.1.bias"
            ]
        );
        assert_eq!(named[0].shape, [3, 4]);
        assert_eq!(named[3].shape, [2]);
        let w: Vec<f32> = net.layers[1].weight.val().into_data().iter::<f32>().collect();
        assert_eq!(named[2].data, w);
    }
}
