//! Fault models: message loss (Bernoulli, and Gilbert–Elliott bursts) and
//! attrition schedules.
//!
//! Loss is drawn independently per sender–receiver pair, as in the MAGEC
//! reference's `bernoulli` model; the burst model keeps a good/bad state per
//! ordered pair, so one robot's radio shadow does not silence the others.
//! The models themselves live with the agent ([`firmware_agent::loss`]),
//! whose receive-side fault injection draws them per sequence number for
//! the software-in-the-loop harness.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub use firmware_agent::loss::LossModel;

/// The radio links between every ordered pair of `n` robots.
#[derive(Clone, Debug)]
pub struct Links {
    model: LossModel,
    n: usize,
    /// Gilbert–Elliott state per ordered pair: `true` = bad.
    bad: Vec<bool>,
}

impl Links {
    pub fn new(model: LossModel, n: usize) -> Links {
        Links {
            model,
            n,
            bad: vec![false; n * n],
        }
    }

    /// Whether one message from `from` reaches `to`.
    pub fn delivers(&mut self, from: usize, to: usize, rng: &mut ChaCha8Rng) -> bool {
        let state = &mut self.bad[from * self.n + to];
        self.model.transmit(state, || rng.random::<f64>())
    }
}

/// Which robot an attrition event removes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Victim {
    /// The lowest-id robot still alive, as the reference's monitor does.
    #[default]
    LowestId,
    /// A uniformly random live robot (seeded).
    Random,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn run(model: LossModel, count: usize) -> (f64, f64) {
        let mut links = Links::new(model, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let outcomes: Vec<bool> = (0..count).map(|_| links.delivers(0, 1, &mut rng)).collect();
        let delivered = outcomes.iter().filter(|&&d| d).count() as f64 / count as f64;
        // Mean length of runs of consecutive losses.
        let mut bursts = 0;
        let mut lost = 0;
        for (i, &d) in outcomes.iter().enumerate() {
            if !d {
                lost += 1;
                if i == 0 || outcomes[i - 1] {
                    bursts += 1;
                }
            }
        }
        (delivered, lost as f64 / bursts.max(1) as f64)
    }

    #[test]
    fn bernoulli_delivers_the_asked_fraction_without_bursts() {
        let (d, burst) = run(LossModel::Bernoulli { delivery: 0.3 }, 100_000);
        assert!((d - 0.3).abs() < 0.01, "{d}");
        // Geometric run lengths: mean 1/(1 − 0.7)… of losses = 1/0.3.
        assert!((burst - 1.0 / 0.3).abs() < 0.1, "{burst}");
    }

    #[test]
    fn gilbert_elliott_keeps_the_fraction_and_makes_bursts() {
        let model = LossModel::bursty(0.5, 20.0);
        assert!((model.mean_delivery() - 0.5).abs() < 1e-12);
        let (d, burst) = run(model, 200_000);
        assert!((d - 0.5).abs() < 0.02, "{d}");
        assert!((burst - 20.0).abs() < 2.0, "{burst}");
    }

    #[test]
    fn extremes_are_exact() {
        assert_eq!(run(LossModel::Bernoulli { delivery: 0.0 }, 1000).0, 0.0);
        assert_eq!(run(LossModel::bursty(1.0, 5.0), 1000).0, 1.0);
    }
}
