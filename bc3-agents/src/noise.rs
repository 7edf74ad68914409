//! Gaussian noise drawn on the CPU from the agent's own seeded stream and uploaded, so that a
//! run's randomness is reproducible and checkpointable whatever the backend.

use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::StandardNormal;

/// `[rows, cols]` of N(0, std^2).
pub fn normal<R: Rng>(rng: &mut R, rows: usize, cols: usize, std: f64, device: &Device) -> Tensor<2> {
    let v: Vec<f32> = (0..rows * cols)
        .map(|_| (std * rng.sample::<f64, _>(StandardNormal)) as f32)
        .collect();
    Tensor::from_data(TensorData::new(v, [rows, cols]), device)
}
