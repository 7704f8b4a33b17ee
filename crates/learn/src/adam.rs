//! Adam (Kingma & Ba), written out so that its state is ours to save and restore: a
//! resumed run continues with the same moments and step count and so gives the same
//! numbers as an uninterrupted one. The update is PyTorch's `torch.optim.Adam`
//! (non-amsgrad, L2 weight decay added to the gradient):
//! `m ← β1 m + (1−β1) g`, `v ← β2 v + (1−β2) g²`,
//! `p ← p − (lr / (1−β1ᵗ)) · m / (√v / √(1−β2ᵗ) + ε)`.

use crate::config::OptimConfig;
use std::collections::HashMap;
use tch::Tensor;

/// Adam over a fixed list of named parameters.
#[derive(Debug)]
pub struct Adam {
    cfg: OptimConfig,
    step: u64,
    params: Vec<(String, Tensor)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

/// Name prefix of the first-moment tensors in a checkpoint.
pub const EXP_AVG: &str = "optimizer.exp_avg.";
/// Name prefix of the second-moment tensors in a checkpoint.
pub const EXP_AVG_SQ: &str = "optimizer.exp_avg_sq.";

impl Adam {
    /// Adam over `params` (sorted by name for a stable order), moments zero.
    pub fn new(mut params: Vec<(String, Tensor)>, cfg: OptimConfig) -> Self {
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let m = params.iter().map(|(_, p)| p.zeros_like()).collect();
        let v = params.iter().map(|(_, p)| p.zeros_like()).collect();
        Adam { cfg, step: 0, params, m, v }
    }

    /// Sets the learning rate of the next steps (warm-up and decay schedules).
    pub fn set_lr(&mut self, lr: f64) {
        self.cfg.lr = lr;
    }

    /// The learning rate of the next step.
    pub fn lr(&self) -> f64 {
        self.cfg.lr
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Names of the parameters it moves.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.params.iter().map(|(n, _)| n.as_str())
    }

    /// Clears the gradients.
    pub fn zero_grad(&mut self) {
        for (_, p) in &mut self.params {
            p.zero_grad();
        }
    }

    /// One update from the current gradients (parameters without a gradient stay).
    pub fn step(&mut self) {
        self.step += 1;
        let c = self.cfg;
        let t = self.step as f64;
        let bc1 = 1.0 - c.beta1.powf(t);
        let bc2_sqrt = (1.0 - c.beta2.powf(t)).sqrt();
        tch::no_grad(|| {
            for (((_, p), m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let g = if c.weight_decay > 0.0 { &g + &*p * c.weight_decay } else { g };
                let _ = m.g_mul_scalar_(c.beta1).g_add_(&(&g * (1.0 - c.beta1)));
                let _ = v.g_mul_scalar_(c.beta2).g_add_(&(&g * &g * (1.0 - c.beta2)));
                let denom = (v.sqrt() / bc2_sqrt).g_add_scalar_(c.eps);
                let _ = p.g_sub_(&(m.divide(&denom) * (c.lr / bc1)));
            }
        });
    }

    /// The moments as named tensors for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for (((n, _), m), v) in self.params.iter().zip(&self.m).zip(&self.v) {
            out.push((format!("{EXP_AVG}{n}"), m.shallow_clone()));
            out.push((format!("{EXP_AVG_SQ}{n}"), v.shallow_clone()));
        }
        out
    }

    /// Restores the moments and the step count; every parameter's moments must be
    /// present with its shape.
    pub fn restore(&mut self, step: u64, tensors: &HashMap<String, Tensor>) -> Result<(), String> {
        for (((n, p), m), v) in self.params.iter().zip(&mut self.m).zip(&mut self.v) {
            for (prefix, dst) in [(EXP_AVG, &mut *m), (EXP_AVG_SQ, &mut *v)] {
                let key = format!("{prefix}{n}");
                let src = tensors.get(&key).ok_or_else(|| format!("no optimizer tensor `{key}`"))?;
                if src.size() != p.size() {
                    return Err(format!("`{key}` has shape {:?}, expected {:?}", src.size(), p.size()));
                }
                tch::no_grad(|| dst.copy_(&src.to_kind(p.kind()).to_device(p.device())));
            }
        }
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn first_steps_match_hand_computed_adam() {
        // f(p) = p², p0 = 1: g = 2p. Step 1 moves p by exactly lr (m̂/√v̂ = 1).
        let p = Tensor::from_slice(&[1.0f32]).set_requires_grad(true);
        let cfg = OptimConfig { lr: 0.1, ..Default::default() };
        let mut adam = Adam::new(vec![("p".into(), p.shallow_clone())], cfg);
        let mut expect = 1.0f64;
        let (mut m, mut v) = (0.0f64, 0.0f64);
        for t in 1..=3 {
            adam.zero_grad();
            (&p * &p).sum(Kind::Float).backward();
            adam.step();
            let g = 2.0 * expect;
            m = 0.9 * m + 0.1 * g;
            v = 0.999 * v + 0.001 * g * g;
            let bc1 = 1.0 - 0.9f64.powi(t);
            let bc2 = 1.0 - 0.999f64.powi(t);
            expect -= 0.1 / bc1 * m / ((v.sqrt() / bc2.sqrt()) + 1e-8);
            let got = p.double_value(&[0]);
            assert!((got - expect).abs() < 1e-6, "step {t}: {got} vs {expect}");
        }
        assert!((p.double_value(&[0]) - 0.7).abs() < 0.01, "three steps of lr 0.1 from 1");
    }

    #[test]
    fn state_round_trips() {
        let p = Tensor::ones([2, 3], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let mut a = Adam::new(vec![("w".into(), p.shallow_clone())], OptimConfig::default());
        (&p * 3.0).sum(Kind::Float).backward();
        a.step();
        let saved: HashMap<String, Tensor> = a.state().into_iter().collect();
        let q = Tensor::ones([2, 3], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let mut b = Adam::new(vec![("w".into(), q)], OptimConfig::default());
        b.restore(1, &saved).unwrap();
        assert_eq!(b.steps(), 1);
        assert!(b.state()[0].1.equal(&a.state()[0].1));
        let mut missing: HashMap<String, Tensor> = a.state().into_iter().collect();
        missing.remove("optimizer.exp_avg_sq.w");
        assert!(b.restore(1, &missing).unwrap_err().contains("exp_avg_sq.w"));
    }
}
