//! PPO's losses as tensor functions (tested on hand-computed values), and
//! gradient clipping by the global norm.
//!
//! It holds no state and must not step an optimiser: the learner takes the
//! losses' gradients, clips them here and applies them.

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Int, Tensor};

/// Log-probability of `actions` `[B]` under `log_p` `[B, K]` (log-softmax).
pub fn action_log_probs(log_p: Tensor<2>, actions: Tensor<1, Int>) -> Tensor<1> {
    let [b] = actions.dims();
    log_p.gather(1, actions.unsqueeze_dim::<2>(1)).reshape([b])
}

/// Entropy of each row of `log_p` `[B, K]` → `[B]`. Masked slots (log-prob
/// ≈ −1e9, probability exactly 0) contribute `0 · (−1e9) = 0`.
pub fn entropy(log_p: Tensor<2>) -> Tensor<1> {
    let [b, _] = log_p.dims();
    (log_p.clone().exp() * log_p).sum_dim(1).reshape([b]).neg()
}

/// PPO's clipped surrogate, as a loss (to minimise):
/// `−mean(min(ρ·A, clip(ρ, 1−ε, 1+ε)·A))`, `ρ = exp(new − old)`.
pub fn clipped_surrogate(
    new_log_probs: Tensor<1>,
    old_log_probs: Tensor<1>,
    advantages: Tensor<1>,
    clip: f32,
) -> Tensor<1> {
    let ratio = (new_log_probs - old_log_probs).exp();
    let surr1 = ratio.clone() * advantages.clone();
    let surr2 = ratio.clamp(1.0 - clip, 1.0 + clip) * advantages;
    surr1.min_pair(surr2).mean().neg()
}

/// The actor's loss: surrogate − `entropy_coef` · mean entropy.
pub fn actor_loss(surrogate: Tensor<1>, mean_entropy: Tensor<1>, entropy_coef: f32) -> Tensor<1> {
    surrogate - mean_entropy.mul_scalar(entropy_coef)
}

/// Huber loss of each error: `e²/2` for `|e| ≤ δ`, `δ(|e| − δ/2)` beyond
/// (written with `min` so it is one smooth expression).
pub fn huber(error: Tensor<1>, delta: f32) -> Tensor<1> {
    let a = error.abs();
    let quad = a.clone().clamp_max(delta);
    let lin = a - quad.clone();
    quad.square().mul_scalar(0.5) + lin.mul_scalar(delta)
}

/// The critic's loss (the reference's `cal_value_loss`): Huber on the
/// normalised target, and with `clipped` the larger of that and the loss of
/// the prediction clipped to within `clip` of the old one.
pub fn value_loss(
    values: Tensor<1>,
    old_values: Tensor<1>,
    targets: Tensor<1>,
    clip: f32,
    huber_delta: f32,
    clipped: bool,
) -> Tensor<1> {
    let original = huber(targets.clone() - values.clone(), huber_delta);
    if !clipped {
        return original.mean();
    }
    let v_clipped = old_values.clone() + (values - old_values).clamp(-clip, clip);
    let clipped = huber(targets - v_clipped, huber_delta);
    original.max_pair(clipped).mean()
}

/// The global L2 norm of `module`'s gradients in `grads`, before any
/// clipping; then every gradient scaled so that the norm is at most
/// `max_norm` (PyTorch's `clip_grad_norm_`, which burn's per-tensor
/// `GradientClipping::Norm` is not).
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f32) -> f64 {
    let total = global_norm(module, grads);
    let factor = max_norm as f64 / (total + 1e-6);
    if factor < 1.0 {
        struct Scale<'a> {
            grads: &'a mut GradientsParams,
            factor: f32,
            seen: Vec<ParamId>,
        }
        impl ModuleVisitor for Scale<'_> {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                if self.seen.contains(&param.id) {
                    return;
                }
                if let Some(g) = self.grads.remove::<D>(param.id) {
                    self.grads.register(param.id, g.mul_scalar(self.factor));
                    self.seen.push(param.id);
                }
            }
        }
        module.visit(&mut Scale {
            grads,
            factor: factor as f32,
            seen: Vec::new(),
        });
    }
    total
}

/// The global L2 norm of `module`'s gradients in `grads` (parameters
/// without a gradient count 0).
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f64 {
    struct SquaredNorm<'a> {
        grads: &'a GradientsParams,
        total: f64,
    }
    impl ModuleVisitor for SquaredNorm<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(param.id) {
                self.total += g.square().sum().into_scalar::<f32>() as f64;
            }
        }
    }
    let mut norm = SquaredNorm { grads, total: 0.0 };
    module.visit(&mut norm);
    norm.total.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation::log_softmax;
    use burn::tensor::{Device, TensorData};
    use firmware_agent::map::MAX_DEGREE;

    use crate::model::{Critic, CriticConfig};

    fn dev() -> Device {
        Device::flex()
    }

    fn t1(v: &[f32]) -> Tensor<1> {
        Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), &dev())
    }

    fn scalar(t: Tensor<1>) -> f64 {
        t.into_scalar::<f32>() as f64
    }

    #[test]
    fn clipped_surrogate_and_entropy_by_hand() {
        // ρ = [0.55/0.5, 0.3/0.5, 0.5/0.25] = [1.1, 0.6, 2.0], A = [1, −1, 2],
        // ε = 0.2:
        //   min(1.1·1, 1.1·1)       = 1.1
        //   min(0.6·−1, 0.8·−1)     = −0.8   (clipped)
        //   min(2.0·2, 1.2·2)       = 2.4    (clipped)
        // loss = −(1.1 − 0.8 + 2.4)/3 = −0.9
        let old = t1(&[0.5f32.ln(), 0.5f32.ln(), 0.25f32.ln()]);
        let new = t1(&[0.55f32.ln(), 0.3f32.ln(), 0.5f32.ln()]);
        let adv = t1(&[1.0, -1.0, 2.0]);
        let s = scalar(clipped_surrogate(new, old, adv, 0.2));
        assert!((s + 0.9).abs() < 1e-6, "{s}");
        // Entropy of [0.5, 0.25, 0.25] with 12 masked slots: 1.5·ln 2.
        let mut logits = vec![crate::model::MASKED_LOGIT; MAX_DEGREE];
        logits[..3].copy_from_slice(&[0.5f32.ln(), 0.25f32.ln(), 0.25f32.ln()]);
        let lp = log_softmax(
            Tensor::<2>::from_data(TensorData::new(logits, [1, MAX_DEGREE]), &dev()),
            1,
        );
        let h = entropy(lp.clone()).mean();
        let want = 1.5 * 2f64.ln();
        assert!((scalar(h.clone()) - want).abs() < 1e-6);
        // Actor loss = −0.9 − 0.01 · 1.5 ln 2.
        let total = scalar(actor_loss(t1(&[-0.9]), h, 0.01));
        assert!((total - (-0.9 - 0.01 * want)).abs() < 1e-6, "{total}");
        // The log-prob of the chosen slot, and of a masked one (finite).
        let picked = action_log_probs(lp, Tensor::<1, Int>::from_data([1i64], &dev()));
        assert!((scalar(picked) - 0.25f64.ln()).abs() < 1e-6);
    }

    #[test]
    fn clipped_huber_value_loss_by_hand() {
        // δ = 1, clip 0.2; V_old = [0, 1, 0], V = [0.5, 1.1, −0.1], R = [2, 1, 0].
        //   s1: clipped V = 0.2; errors 1.5 (orig), 1.8 (clipped);
        //       Huber 1.5 → 1·(1.5 − 0.5) = 1.0, 1.8 → 1.3; max 1.3
        //   s2: clipped V = 1.1 (within); error −0.1 → 0.005
        //   s3: clipped V = −0.1 (within); error 0.1 → 0.005
        // clipped loss = (1.3 + 0.005 + 0.005)/3 = 0.436667
        // plain loss   = (1.0 + 0.005 + 0.005)/3 = 0.336667
        let (v, old, r) = (
            t1(&[0.5, 1.1, -0.1]),
            t1(&[0.0, 1.0, 0.0]),
            t1(&[2.0, 1.0, 0.0]),
        );
        let c = scalar(value_loss(
            v.clone(),
            old.clone(),
            r.clone(),
            0.2,
            1.0,
            true,
        ));
        assert!((c - 1.31 / 3.0).abs() < 1e-6, "{c}");
        let p = scalar(value_loss(v, old, r, 0.2, 1.0, false));
        assert!((p - 1.01 / 3.0).abs() < 1e-6, "{p}");
        // Huber: quadratic inside, linear outside, continuous at δ.
        let h = huber(t1(&[0.0, 0.5, -1.0, 3.0]), 1.0)
            .try_into_vec_as::<f32>()
            .unwrap();
        assert_eq!(h, vec![0.0, 0.125, 0.5, 2.5]);
    }

    #[test]
    fn global_norm_clipping() {
        let dev = Device::flex().autodiff();
        let critic = Critic::seeded(&CriticConfig::lean(), 8, 3, &dev);
        let x = Tensor::<2>::ones([4, 8], &dev);
        let loss = critic.values(x).sum().mul_scalar(1000.0);
        let mut grads = loss.backward();
        let mut g = GradientsParams::from_module(&mut grads, &critic);
        let before = global_norm(&critic, &g);
        assert!(before > 20.0);
        assert_eq!(clip_global_norm(&critic, &mut g, 10.0), before);
        assert!((global_norm(&critic, &g) - 10.0).abs() < 1e-3);
        // Under the limit: unchanged.
        assert!((clip_global_norm(&critic, &mut g, 100.0) - 10.0).abs() < 1e-3);
        assert!((global_norm(&critic, &g) - 10.0).abs() < 1e-3);
    }
}
