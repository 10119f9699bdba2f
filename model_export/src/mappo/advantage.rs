//! Advantages with variable time steps, the value normaliser and the
//! critic's explained variance. Host-side arithmetic in f64: no tensors.
//!
//! It must not run the critic or touch the environment: it takes rewards,
//! durations and values as slices and returns slices, and the learner feeds it.

use serde::{Deserialize, Serialize};

/// Generalised advantage estimation with variable time steps:
///
/// `δ_t = r_t + γ^{Δt_t} · V_{t+1} · (1 − done_t) − V_t`,
/// `A_t = δ_t + (γλ)^{Δt_t} · (1 − done_t) · A_{t+1}`,
/// returns `R_t = A_t + V_t`; `V_T = last_value`. `gamma` and `lambda` are
/// per second and `dts` in seconds. Computed in f64.
///
/// # Panics
/// If the slices differ in length.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dts: &[f32],
    dones: &[bool],
    last_value: f32,
    gamma: f64,
    lambda: f64,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    assert!(
        values.len() == n && dts.len() == n && dones.len() == n,
        "gae: {} rewards, {} values, {} dts, {} dones",
        n,
        values.len(),
        dts.len(),
        dones.len()
    );
    let mut advantages = vec![0.0f32; n];
    let mut returns = vec![0.0f32; n];
    let mut next_value = last_value as f64;
    let mut next_advantage = 0.0f64;
    for t in (0..n).rev() {
        let dt = dts[t].max(0.0) as f64;
        let live = if dones[t] { 0.0 } else { 1.0 };
        let v = values[t] as f64;
        let delta = rewards[t] as f64 + gamma.powf(dt) * next_value * live - v;
        let a = delta + (gamma * lambda).powf(dt) * live * next_advantage;
        advantages[t] = a as f32;
        returns[t] = (a + v) as f32;
        next_value = v;
        next_advantage = a;
    }
    (advantages, returns)
}

/// Running mean and variance of the value targets, debiased (the
/// reference's `ValueNorm`): the critic learns `(R − μ)/σ`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValueNorm {
    pub beta: f64,
    pub epsilon: f64,
    pub var_floor: f64,
    running_mean: f64,
    running_mean_sq: f64,
    debiasing: f64,
}

impl Default for ValueNorm {
    fn default() -> Self {
        ValueNorm::new()
    }
}

impl ValueNorm {
    /// β = 0.99999, ε = 1e-5, variance ≥ 1e-2 (the reference).
    pub fn new() -> ValueNorm {
        ValueNorm {
            beta: 0.99999,
            epsilon: 1e-5,
            var_floor: 1e-2,
            running_mean: 0.0,
            running_mean_sq: 0.0,
            debiasing: 0.0,
        }
    }

    /// Folds in a batch of targets (one weight for the batch, as the
    /// reference with `per_element_update = False`). Non-finite values are
    /// skipped.
    pub fn update(&mut self, xs: &[f32]) {
        let finite: Vec<f64> = xs
            .iter()
            .filter(|x| x.is_finite())
            .map(|&x| x as f64)
            .collect();
        if finite.is_empty() {
            return;
        }
        let n = finite.len() as f64;
        let mean = finite.iter().sum::<f64>() / n;
        let mean_sq = finite.iter().map(|x| x * x).sum::<f64>() / n;
        let w = self.beta;
        self.running_mean = self.running_mean * w + mean * (1.0 - w);
        self.running_mean_sq = self.running_mean_sq * w + mean_sq * (1.0 - w);
        self.debiasing = self.debiasing * w + (1.0 - w);
    }

    /// Debiased mean and variance. Before any update: mean 0, variance at
    /// the floor (as the reference).
    pub fn mean_var(&self) -> (f64, f64) {
        let d = self.debiasing.max(self.epsilon);
        let mean = self.running_mean / d;
        let var = (self.running_mean_sq / d - mean * mean).max(self.var_floor);
        (mean, var)
    }

    pub fn normalize(&self, x: f32) -> f32 {
        let (m, v) = self.mean_var();
        ((x as f64 - m) / v.sqrt()) as f32
    }

    pub fn denormalize(&self, x: f32) -> f32 {
        let (m, v) = self.mean_var();
        (x as f64 * v.sqrt() + m) as f32
    }

    pub(super) fn is_sane(&self) -> bool {
        [
            self.beta,
            self.epsilon,
            self.var_floor,
            self.running_mean,
            self.running_mean_sq,
            self.debiasing,
        ]
        .iter()
        .all(|x| x.is_finite())
            && (0.0..1.0).contains(&self.beta)
            && self.epsilon > 0.0
            && self.var_floor > 0.0
    }
}

/// `(A − mean) / (std + 1e-5)` (population std, as the reference's
/// `nanstd`).
pub fn normalise_advantages(a: &[f32]) -> Vec<f32> {
    let n = a.len() as f64;
    let mean = a.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = a.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    let std = var.sqrt();
    a.iter()
        .map(|&x| ((x as f64 - mean) / (std + 1e-5)) as f32)
        .collect()
}

/// How much of the targets' variance the predictions explain:
/// `1 − Var(target − prediction) / Var(target)` (1 is perfect, 0 is no
/// better than predicting the mean, negative is worse). `NaN` when the
/// targets do not vary or the slices are empty.
///
/// # Panics
/// If the slices differ in length.
pub fn explained_variance(predictions: &[f32], targets: &[f32]) -> f64 {
    assert_eq!(predictions.len(), targets.len(), "explained_variance");
    let n = targets.len() as f64;
    if targets.is_empty() {
        return f64::NAN;
    }
    let var = |xs: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = xs.collect();
        let mean = v.iter().sum::<f64>() / n;
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n
    };
    let target_var = var(&mut targets.iter().map(|&t| t as f64));
    if target_var <= 0.0 {
        return f64::NAN;
    }
    let residual = var(&mut predictions
        .iter()
        .zip(targets)
        .map(|(&p, &t)| t as f64 - p as f64));
    1.0 - residual / target_var
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f64, tol: f64) -> bool {
        (a as f64 - b).abs() < tol
    }

    #[test]
    fn gae_by_hand() {
        // γ = 0.9, λ = 0.5 (γλ = 0.45); r = [1, 0, 2], V = [0.5, 1.0, 0.2],
        // Δt = [1, 2, 1].
        let (r, v, dt) = ([1.0, 0.0, 2.0], [0.5, 1.0, 0.2], [1.0, 2.0, 1.0]);
        // Episode ends at t = 2 (last value ignored):
        // δ2 = 2 − 0.2 = 1.8                       A2 = 1.8
        // δ1 = 0 + 0.9²·0.2 − 1 = −0.838           A1 = −0.838 + 0.45²·1.8 = −0.4735
        // δ0 = 1 + 0.9·1.0 − 0.5 = 1.4             A0 = 1.4 + 0.45·(−0.4735) = 1.186925
        // R = A + V = [1.686925, 0.5265, 2.0]
        let (a, ret) = gae(&r, &v, &dt, &[false, false, true], 10.0, 0.9, 0.5);
        for (x, y) in a.iter().zip([1.186925, -0.4735, 1.8]) {
            assert!(close(*x, y, 1e-6), "{a:?}");
        }
        for (x, y) in ret.iter().zip([1.686925, 0.5265, 2.0]) {
            assert!(close(*x, y, 1e-6), "{ret:?}");
        }
        // Cut short, bootstrapped from V_T = 10:
        // δ2 = 2 + 0.9·10 − 0.2 = 10.8             A2 = 10.8
        // A1 = −0.838 + 0.2025·10.8 = 1.349;       A0 = 1.4 + 0.45·1.349 = 2.00705
        let (a, _) = gae(&r, &v, &dt, &[false; 3], 10.0, 0.9, 0.5);
        for (x, y) in a.iter().zip([2.00705, 1.349, 10.8]) {
            assert!(close(*x, y, 1e-5), "{a:?}");
        }
        // An episode boundary after t = 1 stops both the value and the trace:
        // A2 = 10.8;  A1 = δ1 = 0 − 1 = −1;  A0 = 1.4 + 0.45·(−1) = 0.95
        let (a, _) = gae(&r, &v, &dt, &[false, true, false], 10.0, 0.9, 0.5);
        for (x, y) in a.iter().zip([0.95, -1.0, 10.8]) {
            assert!(close(*x, y, 1e-5), "{a:?}");
        }
        let (a, r) = gae(&[], &[], &[], &[], 1.0, 0.9, 0.5);
        assert!(a.is_empty() && r.is_empty());
    }

    #[test]
    fn value_norm_by_hand() {
        let mut vn = ValueNorm::new();
        // Before any update: mean 0, variance at the floor 0.01 (σ = 0.1).
        assert!(close(vn.denormalize(1.0), 0.1, 1e-7));
        // One batch [1, 2, 3]: the debiased mean is 2, the mean square 14/3,
        // the variance 14/3 − 4 = 2/3.
        vn.update(&[1.0, 2.0, 3.0]);
        let (m, v) = vn.mean_var();
        assert!(
            (m - 2.0).abs() < 1e-9 && (v - 2.0 / 3.0).abs() < 1e-9,
            "{m} {v}"
        );
        assert!(close(vn.normalize(2.0), 0.0, 1e-6));
        assert!(close(vn.normalize(3.0), 1.5f64.sqrt(), 1e-6));
        for x in [-4.0f32, 0.5, 7.0] {
            assert!(close(vn.denormalize(vn.normalize(x)), x as f64, 1e-5));
        }
        // A second batch [5, 5]: weights (1 − β)β and (1 − β), debiased by
        // their sum, so the mean is ≈ (2β + 5)/(1 + β) → 3.5 (β ≈ 1).
        vn.update(&[5.0, 5.0, f32::NAN]);
        let (m, _) = vn.mean_var();
        assert!((m - 3.5).abs() < 1e-4, "{m}");
        // A constant target: the variance is floored.
        let mut c = ValueNorm::new();
        c.update(&[4.0; 8]);
        assert!((c.mean_var().1 - 1e-2).abs() < 1e-9);
    }

    #[test]
    fn explained_variance_by_hand() {
        // Targets [1, 2, 3, 4]: variance 1.25.
        let t = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(explained_variance(&t, &t), 1.0);
        // Predicting the mean explains nothing.
        assert_eq!(explained_variance(&[2.5; 4], &t), 0.0);
        // Residuals [1, 0, 0, −1]: variance 0.5, so 1 − 0.5/1.25 = 0.6.
        let ev = explained_variance(&[0.0, 2.0, 3.0, 5.0], &t);
        assert!((ev - 0.6).abs() < 1e-12, "{ev}");
        // A constant offset is not penalised (variance of the residual).
        assert!((explained_variance(&[11.0, 12.0, 13.0, 14.0], &t) - 1.0).abs() < 1e-12);
        assert!(explained_variance(&[1.0; 3], &[2.0; 3]).is_nan());
        assert!(explained_variance(&[], &[]).is_nan());
        let a = normalise_advantages(&[1.0, 3.0]);
        assert!(
            (a[0] + 1.0).abs() < 1e-4 && (a[1] - 1.0).abs() < 1e-4,
            "{a:?}"
        );
    }
}
