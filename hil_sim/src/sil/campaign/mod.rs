//! The fault campaign (`hil-sim sil --faults campaign`): a seeded plan of
//! faults for a SIL run, and the measures of how the fleet recovered.
//!
//! # The plan
//!
//! [`CampaignPlan::generate`] draws, from the scenario's seed alone (the same
//! seed, duration and fleet size give the same plan), eight faults:
//!
//! - two **SIGKILLs** of random agents (distinct where the fleet allows),
//!   each followed by a **restart** after 20–60 s: the same binary with the
//!   same configuration file, so it counts its next boot
//!   (`agent-<i>.boot`), its peers take its frames again, and the harness
//!   drives its robot on from where it stopped;
//! - two **SIGSTOP freezes** (10–40 s) of random agents;
//! - three fleet-wide **message-loss bursts**: one at 0 % delivery for
//!   30–60 s (every peer message sent in it is lost at every receiver) and
//!   two at a delivery drawn in [0, 0.5) for 20–60 s, on top of the
//!   scenario's own loss (a message the scenario's model delivers is kept
//!   with the burst's probability). They are [`LossWindow`]s in every
//!   agent's `fault_injection`, judged by each message's send time;
//! - one forward **jump of the harness's published clock** by 30 s.
//!
//! The faults take turns in the middle half of the run, `[0.1, 0.6]` of
//! the duration, in a seeded order, one slot each (the 0 % burst two); a
//! fault lasts its drawn length or 70 % of its slot, whichever is shorter,
//! so the plan fits any `--duration` and the last 40 % of the run shows the
//! recovery. Times are fleet time, the clock the harness publishes (after
//! the jump they include it).
//!
//! # The clock jump
//!
//! At the jump the published clock goes from `t` to `t + 30 s + step` in
//! one step. The world does not move for those 30 s: the robots take one
//! ordinary step (they do not teleport), and no one visits anything, so the
//! idleness of every node jumps by 30 s (the ground truth integrates it, and
//! the run's idleness figures include it). Agents see the same: their
//! clock jumps, waits and periodic messages fall due at once. The run still
//! ends at `--duration` of fleet time, so it has 30 s fewer of motion; the
//! harness paces the wall clock by the time it simulated, not by the jump.
//!
//! # What it reports ([`CampaignReport`])
//!
//! - every fault as injected (kind, agent, fleet time, duration), and which
//!   planned ones could not be (an agent already gone);
//! - **crashes**: agent processes that ended in any way the harness did not
//!   cause (exited on their own, non-zero at the stop, killed by a signal it
//!   did not send); must be 0;
//! - for each **blackout** (loss burst, freeze, clock jump, and the down
//!   time of a killed agent until its restart) the time from its end until
//!   every node of the map has been visited again (ground truth), and the
//!   worst of them; beside them, the same time measured from fault-free
//!   instants of the run, for scale;
//! - for each **restart**: when the harness saw its liveliness token again,
//!   which live peers logged it back, its decisions after the restart, and
//!   its **belief recovery**, from the belief digests in the run log (every
//!   agent sends one every `digest_period_s`, 10 s): a digest's error is the
//!   mean over the nodes of |believed − true last visit| at the digest's
//!   time, and the restarted agent has caught up at its first digest that
//!   knows every node with an error within 10 % (+0.5 s) of the larger of
//!   its peers' error at that time and the fleet's ordinary error (every
//!   agent's digests in the 30 s before the first fault). Beside it, how far
//!   its belief ran *ahead* of the truth (visits that never happened) and
//!   how far the peers' beliefs ran ahead in the 120 s after the restart:
//!   an agent starting its patrol counts every node as visited at its start
//!   time (`Agent::start_belief`), which after a restart is not true; that
//!   is only a placeholder which the peers' digests replace, and which its
//!   own digests send as unknown ([`UNKNOWN_VISIT_S`]; a digest's error
//!   counts its known nodes, and caught up needs every node known), so the
//!   report shows whether anything false still spreads;
//! - **log completeness**: for every agent and boot, the sequence numbers
//!   of the proto frames it sent (peer messages, decision records, goals)
//!   found in the run log, with every gap from 1 to the highest and where it
//!   falls; for the boot of each agent that ran to a clean stop, its final
//!   `msgs_out` (proto frames and telemetry documents it published) against
//!   the frames and documents of that boot in the log. A frozen agent's
//!   Zenoh sessions are closed by its peers' (and its own) lease while it is
//!   stopped, so what it published just before the SIGSTOP or just after
//!   the SIGCONT, before they are open again, can be lost on the way: such
//!   gaps are marked `at_resume`, and the report says whether the log is
//!   complete, or complete but for those.

//!
//! # Where it lives
//!
//! - [`plan`]: the plan, drawn from the seed (what the harness injects);
//! - [`report`]: the report's types and its text form;
//! - [`analysis`]: the measures, from the run log and the harness's record
//!   of what happened.

mod analysis;
mod plan;
mod report;
#[cfg(test)]
mod tests;

pub use analysis::{Inputs, Restart, VisitHistory, report};
pub use plan::{CLOCK_JUMP_S, CampaignPlan, FaultKind, PlannedFault};
pub use report::{
    BeliefRecovery, Blackout, CampaignReport, CoverReference, Gap, InjectedFault, LogCompleteness,
    RestartReport, Stream,
};
