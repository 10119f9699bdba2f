//! Same seed ⇒ bit-identical results; another seed ⇒ another run.

use firmware_agent::strategy::StrategyKind;
use hil_sim::scenario::{RunOutput, Scenario, StartMode};

fn noisy(strategy: StrategyKind, seed: u64) -> Scenario {
    Scenario {
        strategy,
        seed,
        speed_noise: 0.2,
        start: StartMode::Random,
        burst: Some(5.0),
        comms: 0.5,
        ..Scenario::default()
    }
}

/// Everything but the wall-clock time, as exact bits.
fn fingerprint(out: &RunOutput) -> String {
    let mut s = serde_json::to_value(&out.summary).unwrap().to_string();
    for x in &out.series {
        s.push_str(&format!(
            "|{:x},{:x},{:x},{}",
            x.avg_idleness_s.to_bits(),
            x.max_idleness_s.to_bits(),
            x.stddev_idleness_s.to_bits(),
            x.agents_alive
        ));
    }
    s
}

#[test]
fn same_seed_gives_bit_identical_results() {
    for k in StrategyKind::ALL {
        let a = noisy(k, 42).run(true).unwrap();
        let b = noisy(k, 42).run(true).unwrap();
        assert_eq!(a.series.len(), 1801);
        assert_eq!(fingerprint(&a), fingerprint(&b), "{k}");
    }
}

#[test]
fn another_seed_gives_another_run() {
    for k in StrategyKind::ALL {
        let a = noisy(k, 1).run(true).unwrap();
        let b = noisy(k, 2).run(true).unwrap();
        assert_ne!(fingerprint(&a), fingerprint(&b), "{k}");
    }
}
