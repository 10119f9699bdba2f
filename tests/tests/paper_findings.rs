//! The MAGEC paper's qualitative findings about the classic baselines, in the
//! headline scenario (radius 40 m, 10 % of messages delivered, robots lost at
//! 300 s and 1100 s): AHPA, which only adapts when the attrition notice gets
//! through, leaves the lost robots' cells unpatrolled; SEBS, which shares
//! visits, degrades far less.

use firmware_agent::strategy::StrategyKind;
use hil_sim::scenario::Scenario;

const SEEDS: u64 = 3;

/// Mean over seeds of the idleness averaged over the last 300 s of 1800 s.
fn late_idleness(strategy: StrategyKind, attrition: bool) -> f64 {
    let mut total = 0.0;
    for seed in 0..SEEDS {
        let s = Scenario {
            strategy,
            seed,
            attrition_s: if attrition {
                vec![300.0, 1100.0]
            } else {
                vec![]
            },
            ..Scenario::default()
        };
        let out = s.run(true).expect("runs");
        let late: Vec<f64> = out
            .series
            .iter()
            .filter(|x| x.t_s > 1500.0)
            .map(|x| x.avg_idleness_s)
            .collect();
        total += late.iter().sum::<f64>() / late.len() as f64;
    }
    total / SEEDS as f64
}

#[test]
fn ahpa_suffers_from_lost_attrition_notices_and_sebs_does_not() {
    let ahpa = late_idleness(StrategyKind::Ahpa, true) / late_idleness(StrategyKind::Ahpa, false);
    let sebs = late_idleness(StrategyKind::Sebs, true) / late_idleness(StrategyKind::Sebs, false);
    eprintln!("late idleness with / without attrition: ahpa {ahpa:.2}×, sebs {sebs:.2}×");
    assert!(ahpa >= 2.0, "AHPA degrades only {ahpa:.2}×");
    assert!(
        sebs < ahpa / 2.0,
        "SEBS degrades {sebs:.2}×, AHPA {ahpa:.2}×"
    );
}
