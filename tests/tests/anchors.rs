//! The figures every correct simulator must reproduce on Cumberland
//! (`shared/reference/anchors.md` §1.2): the cyclic strategy's exact values
//! and the lower bound no strategy can beat.

use firmware_agent::strategy::StrategyKind;
use hil_sim::scenario::{RunOutput, Scenario, StartMode};

fn cumberland(agents: usize, strategy: StrategyKind, duration_s: f64) -> Scenario {
    Scenario {
        map: "cumberland".into(),
        agents,
        strategy,
        duration_s,
        speed_mps: 0.52,
        obs_radius_m: f64::INFINITY,
        comms: 1.0,
        attrition_s: vec![],
        ..Scenario::default()
    }
}

fn run(s: &Scenario) -> RunOutput {
    s.run(false).expect("scenario runs")
}

fn within(value: f64, target: f64, rel: f64) -> bool {
    (value - target).abs() <= rel * target
}

#[test]
fn one_cyclic_robot_matches_the_optimal_tour() {
    let out = run(&cumberland(1, StrategyKind::Cyclic, 36000.0));
    let i = out.summary.idleness;
    assert!(
        within(i.worst_idleness_s, 717.9, 0.01),
        "worst {}",
        i.worst_idleness_s
    );
    assert!(
        within(i.avg_idleness_s, 321.0, 0.03),
        "avg {}",
        i.avg_idleness_s
    );
}

#[test]
fn six_cyclic_robots_spread_on_the_tour_match_the_anchor() {
    let mut s = cumberland(6, StrategyKind::Cyclic, 36000.0);
    s.start = StartMode::Tour;
    let i = run(&s).summary.idleness;
    assert!(
        within(i.worst_idleness_s, 119.7, 0.03),
        "worst {}",
        i.worst_idleness_s
    );
    assert!(
        within(i.avg_idleness_s, 47.9, 0.03),
        "avg {}",
        i.avg_idleness_s
    );
    assert!(
        within(i.mean_interval_s, 68.4, 0.03),
        "interval {}",
        i.mean_interval_s
    );
}

/// 27.3 s is the lower bound on time-averaged idleness for 6 robots at
/// 0.52 m/s on Cumberland, whatever the strategy; and every rule that looks
/// at idleness must beat the random walk.
#[test]
fn no_strategy_beats_the_lower_bound_and_all_beat_random() {
    for start in [StartMode::Initial, StartMode::Random, StartMode::Tour] {
        for seed in 0..3 {
            let avg = |k| {
                let mut s = cumberland(6, k, 1800.0);
                s.start = start;
                s.seed = seed;
                run(&s).summary.idleness.avg_idleness_s
            };
            let random = avg(StrategyKind::Random);
            for k in StrategyKind::ALL {
                let a = avg(k);
                assert!(
                    a >= 27.3,
                    "{k} ({start:?}, seed {seed}): {a} s is below the lower bound"
                );
                if k != StrategyKind::Random {
                    assert!(
                        a < random,
                        "{k} ({start:?}, seed {seed}): {a} s does not beat random's {random} s"
                    );
                }
            }
        }
    }
}

/// The headline scenario (attrition, lossy radio, radius 40 m) too.
#[test]
fn default_scenario_respects_the_bound() {
    for k in StrategyKind::ALL {
        let s = Scenario {
            strategy: k,
            ..Scenario::default()
        };
        let out = run(&s);
        assert!(out.summary.idleness.avg_idleness_s >= 27.3, "{k}");
        assert_eq!(out.summary.agents_lost, 2, "{k}");
    }
}
