//! A module's float parameters by their path (`layers.0.weight`), as plain `f32` arrays, for
//! exporting networks to other frameworks (`bc3-bench export` writes them as safetensors) and
//! for setting them from outside (SB3's `set_parameters` in the Python package).

use std::collections::{BTreeMap, BTreeSet};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Tensor, TensorData};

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

/// Why parameters could not be set from named tensors.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NamedTensorError {
    /// A tensor's shape is not its parameter's.
    #[error("{name}: shape {given:?} given, the network's is {expected:?}")]
    Shape {
        /// The parameter.
        name: String,
        /// The given shape.
        given: Vec<usize>,
        /// The parameter's shape.
        expected: Vec<usize>,
    },
    /// A tensor's values do not fill its shape, or are not finite.
    #[error("{name}: {problem}")]
    Values {
        /// The parameter.
        name: String,
        /// What is wrong.
        problem: String,
    },
    /// Names that no parameter has.
    #[error("no parameter is named {}; the names are those get_parameters gives", .0.join(", "))]
    Unknown(Vec<String>),
}

/// Replaces the parameters whose `prefix.<path>` is given, keeping the rest.
struct Replace<'g> {
    prefix: String,
    path: Vec<String>,
    given: &'g BTreeMap<String, &'g NamedTensor>,
    used: BTreeSet<String>,
    error: Option<NamedTensorError>,
}

impl Replace<'_> {
    fn name(&self) -> String {
        let mut name = self.prefix.clone();
        for part in &self.path {
            name.push('.');
            name.push_str(part);
        }
        name
    }
}

impl ModuleMapper for Replace<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_owned());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let name = self.name();
        let Some(new) = self.given.get(&name).copied() else {
            return param;
        };
        if self.error.is_some() {
            return param;
        }
        let expected = param.val().dims().to_vec();
        let problem = if new.shape != expected {
            Some(NamedTensorError::Shape {
                name: name.clone(),
                given: new.shape.clone(),
                expected: expected.clone(),
            })
        } else if new.data.len() != expected.iter().product::<usize>() {
            Some(NamedTensorError::Values {
                name: name.clone(),
                problem: format!("{} values for shape {expected:?}", new.data.len()),
            })
        } else {
            new.data
                .iter()
                .find(|v| !v.is_finite())
                .map(|v| NamedTensorError::Values {
                    name: name.clone(),
                    problem: format!("holds {v}"),
                })
        };
        if let Some(problem) = problem {
            self.error = Some(problem);
            return param;
        }
        self.used.insert(name);
        param.map(|t| {
            let values = Tensor::<D>::from_data(TensorData::new(new.data.clone(), expected), &t.device());
            values.set_require_grad(t.is_require_grad())
        })
    }
}

/// `module` with each float parameter named `prefix.<path>` in `given` set to the given values
/// (the others kept), and the names it used. Shapes must match; values must be finite.
pub fn load_named_tensors<M: Module>(
    prefix: &str,
    module: M,
    given: &BTreeMap<String, &NamedTensor>,
) -> Result<(M, BTreeSet<String>), NamedTensorError> {
    let mut replace = Replace {
        prefix: prefix.to_owned(),
        path: Vec::new(),
        given,
        used: BTreeSet::new(),
        error: None,
    };
    let module = module.map(&mut replace);
    match replace.error {
        Some(e) => Err(e),
        None => Ok((module, replace.used)),
    }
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

    #[test]
    fn given_tensors_replace_their_parameters_and_bad_ones_are_refused() {
        let device = device_by_name("flex").unwrap();
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let net = Mlp::new(&[3, 4, 2], Activation::Relu, &mut rng, &device);
        let before = named_tensors("actor", &net);
        let bias = NamedTensor {
            data: vec![7.0, -3.0],
            ..before[3].clone()
        };
        let given = BTreeMap::from([(bias.name.clone(), &bias)]);
        let (loaded, used) = load_named_tensors("actor", net.clone(), &given).unwrap();
        assert_eq!(used, BTreeSet::from(["actor.layers.1.bias".to_owned()]));
        let after = named_tensors("actor", &loaded);
        assert_eq!(after[3].data, [7.0, -3.0]);
        assert_eq!(after[..3], before[..3]);
        assert_eq!(
            loaded.layers[1].bias.as_ref().map(|b| b.val().is_require_grad()),
            net.layers[1].bias.as_ref().map(|b| b.val().is_require_grad())
        );
        // A wrong shape, a short tensor and a NaN are refused by name.
        let wrong = NamedTensor {
            shape: vec![4, 3],
            ..before[0].clone()
        };
        let short = NamedTensor {
            data: vec![1.0],
            ..before[3].clone()
        };
        let nan = NamedTensor {
            data: vec![f32::NAN, 0.0],
            ..before[3].clone()
        };
        for (bad, says) in [
            (&wrong, "shape [4, 3] given"),
            (&short, "1 values"),
            (&nan, "holds NaN"),
        ] {
            let given = BTreeMap::from([(bad.name.clone(), bad)]);
            let e = load_named_tensors("actor", net.clone(), &given)
                .unwrap_err()
                .to_string();
            assert!(e.contains(&bad.name) && e.contains(says), "{e}");
        }
    }
}
