//! The campaign's plan: eight faults drawn from the scenario's seed alone
//! (see the module above for what and when). Owns the drawing and the
//! plan's text; injects nothing (the harness does).
//!
//! It must not depend on a run: the plan is fixed from the seed, the duration
//! and the fleet size alone, before any agent starts, so `--plan-only` prints
//! what a run would inject.

use firmware_agent::loss::LossWindow;
use proto::AgentId;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::sil::Freeze;
use crate::world::derive_seed;

/// What a fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// SIGKILL an agent, restart it `for_s` later.
    Sigkill,
    /// SIGSTOP an agent for `for_s`.
    Sigstop,
    /// Fleet-wide message loss for `for_s`.
    LossBurst,
    /// The published clock jumps forward by `for_s`.
    ClockJump,
}

impl FaultKind {
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Sigkill => "sigkill",
            FaultKind::Sigstop => "sigstop",
            FaultKind::LossBurst => "loss_burst",
            FaultKind::ClockJump => "clock_jump",
        }
    }
}

/// One fault of the plan.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PlannedFault {
    pub kind: FaultKind,
    /// The agent (SIGKILL, SIGSTOP); none for the fleet-wide faults.
    pub agent: Option<AgentId>,
    /// Fleet time it starts, seconds.
    pub at_s: f64,
    /// Seconds until the restart (SIGKILL), the SIGCONT (SIGSTOP) or the
    /// burst's end; for a clock jump, how far the clock jumps.
    pub for_s: f64,
    /// Fraction of messages kept during a loss burst.
    pub delivery: Option<f64>,
}

impl PlannedFault {
    /// Fleet time it ends: the restart, the SIGCONT, the burst's end, the
    /// clock's time right after the jump.
    pub fn end_s(&self) -> f64 {
        self.at_s + self.for_s
    }
}

/// The campaign of one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignPlan {
    /// The scenario seed it was drawn from.
    pub seed: u64,
    pub duration_s: f64,
    pub agents: usize,
    /// In order of start time.
    pub faults: Vec<PlannedFault>,
}

/// Share of the run before the first fault's slot, and where the last ends.
const SPAN: (f64, f64) = (0.1, 0.6);
/// A fault lasts at most this share of its slot, and ends before 85 % of it.
const MAX_SHARE: f64 = 0.7;
const END_SHARE: f64 = 0.85;
/// How far the clock jumps, seconds (at most `MAX_SHARE` of its slot).
pub const CLOCK_JUMP_S: f64 = 30.0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Spec {
    Kill,
    Freeze,
    Blackout,
    Burst,
    Jump,
}

impl Spec {
    fn weight(self) -> f64 {
        if self == Spec::Blackout { 2.0 } else { 1.0 }
    }
}

/// `x` rounded to a tenth of a second (the harness's step).
fn tenth(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

impl CampaignPlan {
    /// The plan for a run of `duration_s` with `agents` agents, drawn from
    /// `seed` (the scenario's). See the module documentation.
    pub fn generate(seed: u64, duration_s: f64, agents: usize) -> CampaignPlan {
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 500));
        let mut specs = [
            Spec::Kill,
            Spec::Kill,
            Spec::Freeze,
            Spec::Freeze,
            Spec::Blackout,
            Spec::Burst,
            Spec::Burst,
            Spec::Jump,
        ];
        // Fisher–Yates, seeded.
        for i in (1..specs.len()).rev() {
            let j = rng.random_range(0..=i);
            specs.swap(i, j);
        }
        let total: f64 = specs.iter().map(|s| s.weight()).sum();
        let duration = if duration_s.is_finite() {
            duration_s.max(0.0)
        } else {
            0.0
        };
        let unit = (SPAN.1 - SPAN.0) * duration / total;
        let mut cursor = SPAN.0 * duration;
        let mut killed: Vec<AgentId> = Vec::new();
        let mut faults = Vec::with_capacity(specs.len());
        for spec in specs {
            let slot = unit * spec.weight();
            let nominal = match spec {
                Spec::Kill => rng.random_range(20.0..60.0),
                Spec::Freeze => rng.random_range(10.0..40.0),
                Spec::Blackout => rng.random_range(30.0..60.0),
                Spec::Burst => rng.random_range(20.0..60.0),
                Spec::Jump => CLOCK_JUMP_S,
            };
            let for_s = tenth(f64::min(nominal, MAX_SHARE * slot));
            let room = (END_SHARE * slot - for_s).max(0.0);
            let at_s = tenth(cursor + rng.random::<f64>() * room);
            let any_agent =
                |rng: &mut ChaCha8Rng| (agents > 0).then(|| rng.random_range(0..agents) as AgentId);
            let (kind, agent, delivery) = match spec {
                Spec::Kill => {
                    // A different agent from the first kill's, if there is one.
                    let fresh: Vec<AgentId> = (0..agents as AgentId)
                        .filter(|a| !killed.contains(a))
                        .collect();
                    let agent = if fresh.is_empty() {
                        any_agent(&mut rng)
                    } else {
                        Some(fresh[rng.random_range(0..fresh.len())])
                    };
                    killed.extend(agent);
                    (FaultKind::Sigkill, agent, None)
                }
                Spec::Freeze => (FaultKind::Sigstop, any_agent(&mut rng), None),
                Spec::Blackout => (FaultKind::LossBurst, None, Some(0.0)),
                Spec::Burst => (
                    FaultKind::LossBurst,
                    None,
                    Some((rng.random_range(0.0..0.5) * 100.0_f64).round() / 100.0),
                ),
                Spec::Jump => (FaultKind::ClockJump, None, None),
            };
            faults.push(PlannedFault {
                kind,
                agent,
                at_s,
                for_s,
                delivery,
            });
            cursor += slot;
        }
        faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        // Faults on an agent need one.
        faults.retain(|f| {
            f.agent.is_some() || !matches!(f.kind, FaultKind::Sigkill | FaultKind::Sigstop)
        });
        CampaignPlan {
            seed,
            duration_s,
            agents,
            faults,
        }
    }

    /// The loss bursts as the agents' loss windows.
    pub fn loss_windows(&self) -> Vec<LossWindow> {
        self.of(FaultKind::LossBurst)
            .map(|f| LossWindow {
                from_s: f.at_s,
                until_s: f.end_s(),
                delivery: f.delivery.unwrap_or(0.0),
            })
            .collect()
    }

    /// The freezes, in the harness's form.
    pub fn freezes(&self) -> Vec<Freeze> {
        self.of(FaultKind::Sigstop)
            .filter_map(|f| {
                Some(Freeze {
                    agent: f.agent?,
                    at_s: f.at_s,
                    for_s: f.for_s,
                })
            })
            .collect()
    }

    /// The kills: (agent, kill time, restart time).
    pub fn kills(&self) -> Vec<(AgentId, f64, f64)> {
        self.of(FaultKind::Sigkill)
            .filter_map(|f| Some((f.agent?, f.at_s, f.end_s())))
            .collect()
    }

    /// The clock jump: (when, by how much).
    pub fn clock_jump(&self) -> Option<(f64, f64)> {
        self.of(FaultKind::ClockJump)
            .next()
            .map(|f| (f.at_s, f.for_s))
    }

    fn of(&self, kind: FaultKind) -> impl Iterator<Item = &PlannedFault> {
        self.faults.iter().filter(move |f| f.kind == kind)
    }
}

pub(super) fn agent_text(a: Option<AgentId>) -> String {
    a.map_or_else(|| "fleet".to_string(), |a| format!("agent {a}"))
}

pub(super) fn fault_line(
    kind: FaultKind,
    agent: Option<AgentId>,
    at_s: f64,
    for_s: f64,
    delivery: Option<f64>,
) -> String {
    let what = match kind {
        FaultKind::Sigkill => format!("SIGKILL, restarted after {for_s:.1} s"),
        FaultKind::Sigstop => format!("SIGSTOP for {for_s:.1} s"),
        FaultKind::LossBurst => format!(
            "{:.0} % of peer messages delivered for {for_s:.1} s",
            100.0 * delivery.unwrap_or(0.0)
        ),
        FaultKind::ClockJump => format!("clock jumps forward {for_s:.1} s"),
    };
    format!("{at_s:8.1} s  {:<9} {what}", agent_text(agent))
}

impl CampaignPlan {
    /// Prints the plan, one fault a line.
    pub fn print(&self) {
        println!(
            "fault campaign: seed {}, {} agents, {} s, {} faults",
            self.seed,
            self.agents,
            self.duration_s,
            self.faults.len()
        );
        for f in &self.faults {
            println!(
                "  {}",
                fault_line(f.kind, f.agent, f.at_s, f.for_s, f.delivery)
            );
        }
    }
}
