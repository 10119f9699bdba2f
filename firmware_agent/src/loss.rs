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
//!
//! On top of the model, [`LossWindow`]s schedule bursts of loss in fleet
//! time (the SIL fault campaign's blackouts): a message sent inside a window
//! (by its envelope's time stamp, so again a property of the message, not of
//! when it arrives) that the model delivers is kept only with the window's
//! `delivery` probability; `delivery: 0` loses every peer message sent in
//! the window. A restarted sender (a higher `boot`) starts a fresh link: its
//! sequence numbers begin again at 1 and are drawn anew.
//!
//! It owns the models and each sender's link state; it must not drop a frame
//! itself (the agent asks it about frames the gate passed, and drops) nor keep
//! a random stream: every draw is a hash.

use serde::{Deserialize, Serialize};

use proto::{AgentId, Envelope};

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

/// A stretch of fleet time `[from_s, until_s)` in which messages are lost
/// on top of the loss model: one the model delivers is kept with probability
/// `delivery`. In a configuration file:
/// `{"from_s": 120.0, "until_s": 160.0, "delivery": 0.0}`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWindow {
    pub from_s: f64,
    pub until_s: f64,
    pub delivery: f64,
}

impl LossWindow {
    /// Whether fleet time `t` is inside the window.
    pub fn contains(&self, t: f64) -> bool {
        self.from_s <= t && t < self.until_s
    }

    /// Checks the window; the error names the field.
    pub fn validate(&self) -> Result<(), InvalidWindow> {
        let bad = |field: &'static str, problem: String| Err(InvalidWindow { field, problem });
        if !self.from_s.is_finite() {
            return bad(
                "from_s",
                format!("{} is not a time in seconds", self.from_s),
            );
        }
        if !self.until_s.is_finite() {
            return bad(
                "until_s",
                format!("{} is not a time in seconds", self.until_s),
            );
        }
        if self.until_s <= self.from_s {
            return bad(
                "until_s",
                format!(
                    "{} is not after from_s = {} (a window needs a positive length)",
                    self.until_s, self.from_s
                ),
            );
        }
        if !(0.0..=1.0).contains(&self.delivery) {
            return bad(
                "delivery",
                format!("{} is not a probability in [0, 1]", self.delivery),
            );
        }
        Ok(())
    }
}

/// A [`LossWindow`] that makes no sense.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct InvalidWindow {
    /// `from_s`, `until_s` or `delivery`.
    pub field: &'static str,
    pub problem: String,
}

/// Checks every window of a list; the error names the window's index and
/// field, e.g. `windows[2].delivery: 1.5 is not a probability in [0, 1]`.
pub fn validate_windows(windows: &[LossWindow]) -> Result<(), String> {
    for (i, w) in windows.iter().enumerate() {
        w.validate()
            .map_err(|e| format!("windows[{i}].{}: {}", e.field, e.problem))?;
    }
    Ok(())
}

/// Most chain steps one message may advance a Gilbert–Elliott link: a
/// sequence number far ahead (a long silence, or a forged one) costs bounded
/// work; the chain has forgotten its state long before that.
const MAX_CATCH_UP: u32 = 4096;

/// Receive-side loss on one agent: one link per sender, decided by sequence
/// number, plus the scheduled [`LossWindow`]s.
#[derive(Clone, Debug)]
pub struct ReceiveLoss {
    model: LossModel,
    seed: u64,
    receiver: AgentId,
    links: Vec<Link>,
    windows: Vec<LossWindow>,
}

/// One sender's link as the receiver's loss sees it.
#[derive(Clone, Copy, Debug, Default)]
struct Link {
    /// The sender's boot the state below belongs to.
    boot: u32,
    /// The Gilbert–Elliott state (`true` = bad) after the highest sequence
    /// number stepped so far.
    bad: bool,
    stepped: u32,
}

impl ReceiveLoss {
    /// Loss for agent `receiver` from each of `fleet_size` senders.
    pub fn new(model: LossModel, seed: u64, receiver: AgentId, fleet_size: usize) -> ReceiveLoss {
        ReceiveLoss {
            model,
            seed,
            receiver,
            links: vec![Link::default(); fleet_size],
            windows: Vec::new(),
        }
    }

    /// The same with scheduled loss windows (fleet time).
    pub fn with_windows(mut self, windows: Vec<LossWindow>) -> ReceiveLoss {
        self.windows = windows;
        self
    }

    /// The model it draws from.
    pub fn model(&self) -> &LossModel {
        &self.model
    }

    /// The scheduled windows.
    pub fn windows(&self) -> &[LossWindow] {
        &self.windows
    }

    /// Whether message `seq` from `sender` (in the sender's first boot) is
    /// delivered by the model alone, windows aside. A sender outside the
    /// fleet is always delivered (the caller rejects it anyway).
    pub fn delivers(&mut self, sender: AgentId, seq: u32) -> bool {
        self.model_delivers(sender, 1, seq)
    }

    /// Whether the message of envelope `env` is delivered: the model for its
    /// sender, boot and sequence number, then any window its time stamp
    /// falls in (the harshest, if several overlap).
    pub fn delivers_message(&mut self, env: &Envelope) -> bool {
        let kept = self.model_delivers(env.sender, env.boot, env.seq);
        let delivery = self
            .windows
            .iter()
            .filter(|w| w.contains(env.time_s))
            .map(|w| w.delivery)
            .fold(f64::INFINITY, f64::min);
        if !kept || delivery >= 1.0 {
            return kept;
        }
        let seed = boot_seed(self.seed, env.boot);
        uniform(seed, self.receiver, env.sender, env.seq, 3) < delivery
    }

    fn model_delivers(&mut self, sender: AgentId, boot: u32, seq: u32) -> bool {
        let (seed, receiver) = (boot_seed(self.seed, boot), self.receiver);
        let draw = |k: u32, salt: u64| uniform(seed, receiver, sender, k, salt);
        if let LossModel::Bernoulli { .. } = self.model {
            return self.model.transmit(&mut false, || draw(seq, 0));
        }
        let Some(link) = self.links.get_mut(sender as usize) else {
            return true;
        };
        if boot > link.boot {
            // The sender restarted: a new link, numbered from 1 again.
            *link = Link {
                boot,
                ..Link::default()
            };
        }
        if boot < link.boot {
            // A frame of an earlier boot (the replay window refuses it
            // anyway): judged in the current state.
            return self.model.delivers_in(link.bad, draw(seq, 2));
        }
        let Link { bad, stepped, .. } = link;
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

/// The seed for a sender's boot: the configured one for its first boot (and
/// for boot 0, a replay's), so runs without restarts draw as before; a fresh
/// one for each later boot.
fn boot_seed(seed: u64, boot: u32) -> u64 {
    if boot <= 1 {
        return seed;
    }
    let mut z = seed ^ u64::from(boot).wrapping_mul(0xA24B_AED4_963E_E407);
    z = (z ^ (z >> 32)).wrapping_mul(0x9FB2_1C65_1E98_DF25);
    z ^ (z >> 29)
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

    fn env(sender: AgentId, boot: u32, seq: u32, time_s: f64) -> Envelope {
        Envelope {
            fleet: 1,
            sender,
            boot,
            seq,
            time_s,
        }
    }

    #[test]
    fn windows_lose_what_is_sent_inside_them_and_nothing_else() {
        let blackout = LossWindow {
            from_s: 100.0,
            until_s: 140.0,
            delivery: 0.0,
        };
        let half = LossWindow {
            from_s: 200.0,
            until_s: 1200.0,
            delivery: 0.5,
        };
        for model in [
            LossModel::Bernoulli { delivery: 1.0 },
            LossModel::Bernoulli { delivery: 0.4 },
            LossModel::bursty(0.4, 6.0),
        ] {
            let mut plain = ReceiveLoss::new(model.clone(), 7, 1, 3);
            let mut timed =
                ReceiveLoss::new(model.clone(), 7, 1, 3).with_windows(vec![blackout, half]);
            let (mut base, mut kept) = (0, 0);
            for seq in 1..=20_000u32 {
                // One message every 0.1 s of fleet time.
                let t = f64::from(seq) * 0.1;
                let p = plain.delivers(2, seq);
                let w = timed.delivers_message(&env(2, 1, seq, t));
                if blackout.contains(t) {
                    assert!(!w, "{model:?}: seq {seq} at {t} s got through the blackout");
                } else if half.contains(t) {
                    // Only what the model delivers, about half of it.
                    assert!(p || !w);
                    base += u32::from(p);
                    kept += u32::from(w);
                } else {
                    // Outside the windows: exactly the model's decisions.
                    assert_eq!(p, w, "{model:?}: seq {seq} at {t} s");
                }
            }
            let fraction = f64::from(kept) / f64::from(base);
            assert!((fraction - 0.5).abs() < 0.03, "{model:?}: {fraction}");
        }
        // The edges: from_s is inside, until_s is not.
        assert!(blackout.contains(100.0) && !blackout.contains(140.0));
    }

    #[test]
    fn windows_are_deterministic_per_message() {
        let windows = vec![LossWindow {
            from_s: 0.0,
            until_s: 1e9,
            delivery: 0.3,
        }];
        let run = |order: &mut dyn Iterator<Item = u32>| {
            let mut loss = ReceiveLoss::new(LossModel::Bernoulli { delivery: 0.8 }, 5, 0, 2)
                .with_windows(windows.clone());
            let mut out: Vec<(u32, bool)> = order
                .map(|s| (s, loss.delivers_message(&env(1, 1, s, f64::from(s)))))
                .collect();
            out.sort_unstable();
            out
        };
        let forward = run(&mut (1..=400));
        assert_eq!(forward, run(&mut (1..=400).rev()));
        // Another receiver draws differently.
        let mut other = ReceiveLoss::new(LossModel::Bernoulli { delivery: 0.8 }, 5, 1, 2)
            .with_windows(windows.clone());
        let theirs: Vec<bool> = (1..=400)
            .map(|s| other.delivers_message(&env(0, 1, s, f64::from(s))))
            .collect();
        assert_ne!(forward.iter().map(|x| x.1).collect::<Vec<_>>(), theirs);
    }

    #[test]
    fn a_restarted_sender_gets_a_fresh_link() {
        for model in [
            LossModel::Bernoulli { delivery: 0.5 },
            LossModel::bursty(0.5, 10.0),
        ] {
            let mut loss = ReceiveLoss::new(model.clone(), 9, 0, 3);
            let first: Vec<bool> = (1..=300)
                .map(|s| loss.delivers_message(&env(2, 1, s, 1.0)))
                .collect();
            // Boot 1 is what `delivers` judges: runs without restarts are unchanged.
            let mut plain = ReceiveLoss::new(model.clone(), 9, 0, 3);
            let same: Vec<bool> = (1..=300).map(|s| plain.delivers(2, s)).collect();
            assert_eq!(first, same, "{model:?}");
            // After a restart its numbers start again at 1, drawn anew, and
            // the same again for a second receiver with the same history.
            let second: Vec<bool> = (1..=300)
                .map(|s| loss.delivers_message(&env(2, 2, s, 2.0)))
                .collect();
            assert_ne!(first, second, "{model:?}");
            let mut again = ReceiveLoss::new(model.clone(), 9, 0, 3);
            let replayed: Vec<bool> = (1..=300)
                .map(|s| again.delivers_message(&env(2, 2, s, 2.0)))
                .collect();
            assert_eq!(second, replayed, "{model:?}");
            let d = second.iter().filter(|&&d| d).count();
            assert!((100..=200).contains(&d), "{model:?}: {d}");
        }
    }

    #[test]
    fn windows_config_form_and_validation() {
        let w: LossWindow =
            serde_json::from_str(r#"{"from_s": 120, "until_s": 160.5, "delivery": 0}"#).unwrap();
        assert_eq!(
            w,
            LossWindow {
                from_s: 120.0,
                until_s: 160.5,
                delivery: 0.0
            }
        );
        assert!(w.validate().is_ok());
        assert!(
            serde_json::from_str::<LossWindow>(r#"{"from_s": 1, "until_s": 2, "p": 0}"#).is_err()
        );
        let ok = LossWindow {
            from_s: 10.0,
            until_s: 20.0,
            delivery: 0.5,
        };
        for (bad, field) in [
            (
                LossWindow {
                    from_s: f64::NAN,
                    ..ok
                },
                "from_s",
            ),
            (
                LossWindow {
                    until_s: f64::INFINITY,
                    ..ok
                },
                "until_s",
            ),
            (
                LossWindow {
                    until_s: 10.0,
                    ..ok
                },
                "until_s",
            ),
            (LossWindow { until_s: 5.0, ..ok }, "until_s"),
            (
                LossWindow {
                    delivery: 1.5,
                    ..ok
                },
                "delivery",
            ),
            (
                LossWindow {
                    delivery: -0.1,
                    ..ok
                },
                "delivery",
            ),
        ] {
            assert_eq!(bad.validate().unwrap_err().field, field, "{bad:?}");
        }
        let e = validate_windows(&[
            ok,
            LossWindow {
                delivery: 2.0,
                ..ok
            },
        ])
        .unwrap_err();
        assert!(e.starts_with("windows[1].delivery:"), "{e}");
        assert!(validate_windows(&[ok, ok]).is_ok());
    }

    #[test]
    fn a_configuration_names_the_bad_window() {
        use crate::config::{AgentConfig, ConfigError};
        let text = |windows: &str| {
            format!(
                r#"{{"fleet": 1, "agent": 0, "fleet_size": 3, "map": "cumberland", "strategy": "cyclic",
                    "fleet_key": "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f",
                    "fault_injection": {{"loss": {{"model": "bernoulli", "delivery": 1.0}}, "seed": 1,
                                         "windows": {windows}}}}}"#
            )
        };
        let good: AgentConfig =
            serde_json::from_str(&text(r#"[{"from_s": 10, "until_s": 20, "delivery": 0}]"#))
                .unwrap();
        assert!(good.check().is_ok());
        let setup = good.setup_with_boot(1).unwrap();
        assert_eq!(setup.loss.unwrap().windows().len(), 1);
        let bad: AgentConfig = serde_json::from_str(&text(
            r#"[{"from_s": 10, "until_s": 20, "delivery": 0}, {"from_s": 30, "until_s": 25, "delivery": 0}]"#,
        ))
        .unwrap();
        match bad.check() {
            Err(ConfigError::Field { field, problem }) => {
                assert_eq!(field, "fault_injection.windows");
                assert!(problem.starts_with("windows[1].until_s"), "{problem}");
            }
            other => panic!("{other:?}"),
        }
        // Without windows the field is left out, as before.
        let plain = serde_json::to_value(crate::config::FaultInjection {
            loss: LossModel::Bernoulli { delivery: 0.1 },
            seed: 2,
            windows: Vec::new(),
        })
        .unwrap();
        assert_eq!(plain.as_object().unwrap().len(), 2, "{plain}");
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
