//! Message loss: the models (Bernoulli, and Gilbert–Elliott bursts) and the
//! agent's receive-side fault injection.
//!
//! The fast world draws losses from its own random stream
//! (`hil_sim::faults::Links`). An agent process cannot share that stream, so
//! for the software-in-the-loop harness each agent drops peer messages at
//! reception with [`ReceiveLoss`], which decides from a hash of (seed,
//! receiver, sender, sequence number) alone. The same message is then lost or
//! kept however late or often it arrives, and a replay of a recorded run
//! decides exactly as the agent did. In a deployment it is off: the radio
//! loses messages by itself.

use serde::{Deserialize, Serialize};

use proto::AgentId;

/// How messages between two robots get lost. In a configuration file:
/// `{"model": "bernoulli", "delivery": 0.1}` or
/// `{"model": "gilbert_elliott", "p_good_to_bad": .., "p_bad_to_good": .., "delivery_good": .., "delivery_bad": ..}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum LossModel {
    /// Each message arrives with probability `delivery`, independently.
    Bernoulli { delivery: f64 },
    /// Two-state Markov chain per link, stepped once per message: in the good
    /// state messages arrive with `delivery_good`, in the bad one with
    /// `delivery_bad`.
    GilbertElliott {
        p_good_to_bad: f64,
        p_bad_to_good: f64,
        delivery_good: f64,
        delivery_bad: f64,
    },
}

impl LossModel {
    /// A burst model with long-run delivery fraction `delivery` whose loss
    /// bursts last `mean_burst` messages on average (good state always
    /// delivers, bad state never). A burst shorter than the fraction allows
    /// (`(1 − delivery)/delivery` messages) is lengthened to that minimum.
    pub fn bursty(delivery: f64, mean_burst: f64) -> LossModel {
        let delivery = delivery.clamp(0.0, 1.0);
        if delivery <= 0.0 || delivery >= 1.0 {
            return LossModel::Bernoulli { delivery };
        }
        let burst = mean_burst.max((1.0 - delivery) / delivery).max(1.0);
        let p_bad_to_good = 1.0 / burst;
        LossModel::GilbertElliott {
            p_good_to_bad: p_bad_to_good * (1.0 - delivery) / delivery,
            p_bad_to_good,
            delivery_good: 1.0,
            delivery_bad: 0.0,
        }
    }

    /// Checks that every probability is within [0, 1]; the error names the
    /// parameter.
    pub fn validate(&self) -> Result<(), InvalidLoss> {
        let check = |name: &'static str, p: f64| {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                Err(InvalidLoss {
                    parameter: name,
                    value: p,
                })
            }
        };
        match *self {
            LossModel::Bernoulli { delivery } => check("delivery", delivery),
            LossModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                delivery_good,
                delivery_bad,
            } => {
                check("p_good_to_bad", p_good_to_bad)?;
                check("p_bad_to_good", p_bad_to_good)?;
                check("delivery_good", delivery_good)?;
                check("delivery_bad", delivery_bad)
            }
        }
    }

    /// One message over a link whose Gilbert–Elliott state is `bad` (the
    /// Bernoulli model has none): steps the state, then decides delivery.
    /// `draw` gives uniform numbers in [0, 1): one for Bernoulli, two for
    /// Gilbert–Elliott (the flip, then the delivery), so every caller draws
    /// alike.
    pub fn transmit(&self, bad: &mut bool, mut draw: impl FnMut() -> f64) -> bool {
        match *self {
            LossModel::Bernoulli { delivery } => draw() < delivery,
            LossModel::GilbertElliott { .. } => {
                self.step(bad, draw());
                self.delivers_in(*bad, draw())
            }
        }
    }

    /// Flips a Gilbert–Elliott state when the uniform `flip` falls under the
    /// transition probability out of it.
    fn step(&self, bad: &mut bool, flip: f64) {
        if let LossModel::GilbertElliott {
            p_good_to_bad,
            p_bad_to_good,
            ..
        } = *self
        {
            let p = if *bad { p_bad_to_good } else { p_good_to_bad };
            if flip < p {
                *bad = !*bad;
            }
        }
    }

    /// Whether a message is delivered in state `bad`, for the uniform `u`.
    fn delivers_in(&self, bad: bool, u: f64) -> bool {
        match *self {
            LossModel::Bernoulli { delivery } => u < delivery,
            LossModel::GilbertElliott {
                delivery_good,
                delivery_bad,
                ..
            } => u < if bad { delivery_bad } else { delivery_good },
        }
    }

    /// Long-run fraction of messages delivered.
    pub fn mean_delivery(&self) -> f64 {
        match *self {
            LossModel::Bernoulli { delivery } => delivery,
            LossModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                delivery_good,
                delivery_bad,
            } => {
                let total = p_good_to_bad + p_bad_to_good;
                let good = if total > 0.0 {
                    p_bad_to_good / total
                } else {
                    1.0
                };
                good * delivery_good + (1.0 - good) * delivery_bad
            }
        }
    }
}

/// A loss probability outside [0, 1].
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("loss model parameter {parameter} = {value} is not a probability in [0, 1]")]
pub struct InvalidLoss {
    pub parameter: &'static str,
    pub value: f64,
}

/// Most chain steps one message may advance a Gilbert–Elliott link: a
/// sequence number far ahead (a long silence, or a forged one) costs bounded
/// work; the chain has forgotten its state long before that.
const MAX_CATCH_UP: u32 = 4096;

/// Receive-side loss on one agent: one link per sender, decided by sequence
/// number.
#[derive(Clone, Debug)]
pub struct ReceiveLoss {
    model: LossModel,
    seed: u64,
    receiver: AgentId,
    /// Per sender: the Gilbert–Elliott state (`true` = bad) after the
    /// highest sequence number stepped so far.
    links: Vec<(bool, u32)>,
}

impl ReceiveLoss {
    /// Loss for agent `receiver` from each of `fleet_size` senders.
    pub fn new(model: LossModel, seed: u64, receiver: AgentId, fleet_size: usize) -> ReceiveLoss {
        ReceiveLoss {
            model,
            seed,
            receiver,
            links: vec![(false, 0); fleet_size],
        }
    }

    /// The model it draws from.
    pub fn model(&self) -> &LossModel {
        &self.model
    }

    /// Whether message `seq` from `sender` is delivered. A sender outside
    /// the fleet is always delivered (the caller rejects it anyway).
    pub fn delivers(&mut self, sender: AgentId, seq: u32) -> bool {
        let (seed, receiver) = (self.seed, self.receiver);
        let draw = |k: u32, salt: u64| uniform(seed, receiver, sender, k, salt);
        if let LossModel::Bernoulli { .. } = self.model {
            return self.model.transmit(&mut false, || draw(seq, 0));
        }
        let Some((bad, stepped)) = self.links.get_mut(sender as usize) else {
            return true;
        };
        if seq <= *stepped {
            // An older or repeated number is judged in the current state.
            return self.model.delivers_in(*bad, draw(seq, 2));
        }
        // Step the chain once per sequence number skipped (lost before the
        // filter, or never sent), then transmit this one.
        let from = (*stepped).max(seq.saturating_sub(MAX_CATCH_UP));
        for k in from.saturating_add(1)..seq {
            self.model.step(bad, draw(k, 1));
        }
        *stepped = seq;
        // Salt 1 for the flip, 2 for the delivery, as in the catch-up above.
        let mut salt = 0;
        self.model.transmit(bad, || {
            salt += 1;
            draw(seq, salt)
        })
    }
}

/// A uniform number in [0, 1) from the hash of its coordinates (SplitMix64
/// finaliser over a mix of the inputs).
fn uniform(seed: u64, receiver: AgentId, sender: AgentId, seq: u32, salt: u64) -> f64 {
    let mut z = seed
        ^ (u64::from(receiver) << 48)
        ^ (u64::from(sender) << 32)
        ^ u64::from(seq)
        ^ salt.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    for _ in 0..2 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    (z >> 11) as f64 / (1u64 << 53) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcomes(model: LossModel, count: u32) -> Vec<bool> {
        let mut loss = ReceiveLoss::new(model, 11, 1, 3);
        (1..=count).map(|seq| loss.delivers(2, seq)).collect()
    }

    fn mean_burst(o: &[bool]) -> f64 {
        let lost = o.iter().filter(|&&d| !d).count();
        let bursts = o
            .iter()
            .enumerate()
            .filter(|&(i, &d)| !d && (i == 0 || o[i - 1]))
            .count();
        lost as f64 / bursts.max(1) as f64
    }

    #[test]
    fn bernoulli_fraction_and_geometric_bursts() {
        let o = outcomes(LossModel::Bernoulli { delivery: 0.1 }, 100_000);
        let d = o.iter().filter(|&&d| d).count() as f64 / o.len() as f64;
        assert!((d - 0.1).abs() < 0.005, "{d}");
        assert!((mean_burst(&o) - 10.0).abs() < 0.5);
    }

    #[test]
    fn gilbert_elliott_fraction_and_bursts() {
        let o = outcomes(LossModel::bursty(0.5, 20.0), 200_000);
        let d = o.iter().filter(|&&d| d).count() as f64 / o.len() as f64;
        assert!((d - 0.5).abs() < 0.03, "{d}");
        assert!((mean_burst(&o) - 20.0).abs() < 2.5, "{}", mean_burst(&o));
    }

    #[test]
    fn decisions_depend_on_the_message_not_the_arrival_order() {
        for model in [
            LossModel::Bernoulli { delivery: 0.3 },
            LossModel::bursty(0.3, 8.0),
        ] {
            let in_order = outcomes(model.clone(), 500);
            // Skip every third message (lost by the radio before the
            // filter) and see the rest: the survivors are judged alike.
            let mut loss = ReceiveLoss::new(model, 11, 1, 3);
            for seq in (1..=500u32).filter(|s| s % 3 != 0) {
                assert_eq!(loss.delivers(2, seq), in_order[seq as usize - 1], "{seq}");
            }
        }
        // Bernoulli is also free of any order: duplicates agree.
        let mut loss = ReceiveLoss::new(LossModel::Bernoulli { delivery: 0.5 }, 3, 0, 2);
        let first: Vec<bool> = (1..100).map(|s| loss.delivers(1, s)).collect();
        let again: Vec<bool> = (1..100).rev().map(|s| loss.delivers(1, s)).collect();
        assert_eq!(first, again.into_iter().rev().collect::<Vec<_>>());
    }

    #[test]
    fn seeds_and_receivers_draw_differently() {
        let a = outcomes(LossModel::Bernoulli { delivery: 0.5 }, 64);
        let mut other = ReceiveLoss::new(LossModel::Bernoulli { delivery: 0.5 }, 12, 1, 3);
        let b: Vec<bool> = (1..=64).map(|s| other.delivers(2, s)).collect();
        assert_ne!(a, b);
    }

    #[test]
    fn config_form_and_validation() {
        let m: LossModel =
            serde_json::from_str(r#"{"model": "bernoulli", "delivery": 0.1}"#).unwrap();
        assert_eq!(m, LossModel::Bernoulli { delivery: 0.1 });
        assert!(serde_json::from_str::<LossModel>(r#"{"model": "bernoulli", "p": 0.1}"#).is_err());
        let e = LossModel::Bernoulli { delivery: 1.5 }
            .validate()
            .unwrap_err();
        assert_eq!(e.parameter, "delivery");
        assert!(LossModel::bursty(0.2, 10.0).validate().is_ok());
    }

    #[test]
    fn extremes_are_exact() {
        assert!(
            outcomes(LossModel::Bernoulli { delivery: 0.0 }, 1000)
                .iter()
                .all(|d| !d)
        );
        assert!(
            outcomes(LossModel::Bernoulli { delivery: 1.0 }, 1000)
                .iter()
                .all(|&d| d)
        );
    }
}
