//! The training loss of every network (SPEC §5): the four predicted maps against their
//! targets, mean Huber loss per map, weighted and summed.

use crate::GraspOutput;
use tch::{Reduction, Tensor};

/// The training loss: Σ over the four maps (quality, cos, sin, width) of the mean
/// Huber loss, each times its weight (SPEC: all 1).
pub fn grasp_loss(out: &GraspOutput, targets: &[Tensor; 4], delta: f64, weights: &[f64; 4]) -> Tensor {
    out.maps()
        .iter()
        .zip(targets)
        .zip(weights)
        .map(|((p, t), &w)| {
            let l = p.huber_loss(t, Reduction::Mean, delta);
            if w == 1.0 {
                l
            } else {
                l * w
            }
        })
        .reduce(|a, b| a + b)
        .expect("four maps")
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn huber_per_map_weighted_and_summed_by_hand() {
        let z = || Tensor::zeros([1, 1, 2, 2], (Kind::Float, Device::Cpu));
        let out = GraspOutput { quality: z(), cos: z(), sin: z(), width: z() };
        let t = [z() + 0.5, z() + 0.5, z() - 0.5, z() + 2.0];
        // δ = 1: |d| = 0.5 → 0.5·0.5² = 0.125 (quadratic part); |d| = 2 → δ(|d| − δ/2) = 1.5.
        let l = grasp_loss(&out, &t, 1.0, &[1.0, 1.0, 1.0, 1.0]).double_value(&[]);
        assert!((l - (3.0 * 0.125 + 1.5)).abs() < 1e-6, "{l}");
        // Weights scale each map's mean; δ = 0.1 puts every |d| in the linear part.
        let l = grasp_loss(&out, &t, 0.1, &[2.0, 1.0, 0.0, 1.0]).double_value(&[]);
        let lin = |d: f64| 0.1 * (d - 0.05);
        assert!((l - (2.0 * lin(0.5) + lin(0.5) + lin(2.0))).abs() < 1e-6, "{l}");
    }
}
