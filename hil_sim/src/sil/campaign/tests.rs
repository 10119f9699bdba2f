//! The plan: the same seed gives the same plan, every fault fits the
//! duration, and the plan converts to the harness's parts.

use super::*;

#[test]
fn the_same_seed_gives_the_same_plan() {
    for (seed, duration, agents) in [
        (0, 600.0, 6),
        (7, 1800.0, 6),
        (3, 600.0, 2),
        (1, 36000.0, 12),
    ] {
        let a = CampaignPlan::generate(seed, duration, agents);
        let b = CampaignPlan::generate(seed, duration, agents);
        assert_eq!(a, b);
        assert_eq!(
            serde_json::to_string(&a).unwrap(),
            serde_json::to_string(&b).unwrap()
        );
    }
    let a = CampaignPlan::generate(0, 600.0, 6);
    let c = CampaignPlan::generate(1, 600.0, 6);
    assert_ne!(a.faults, c.faults);
}

#[test]
fn the_plan_has_every_fault_and_fits_the_duration() {
    for seed in 0..50 {
        for duration in [60.0, 600.0, 1800.0, 7200.0] {
            let agents = 1 + (seed as usize % 8);
            let p = CampaignPlan::generate(seed, duration, agents);
            let count = |k| p.faults.iter().filter(|f| f.kind == k).count();
            assert_eq!(count(FaultKind::Sigkill), 2, "{p:?}");
            assert_eq!(count(FaultKind::Sigstop), 2);
            assert_eq!(count(FaultKind::LossBurst), 3);
            assert_eq!(count(FaultKind::ClockJump), 1);
            // In order, one after another, inside the middle of the run.
            for w in p.faults.windows(2) {
                assert!(w[0].end_s() <= w[1].at_s + 1e-9, "{w:?}");
            }
            for f in &p.faults {
                assert!(f.at_s >= 0.1 * duration - 1e-9, "{f:?}");
                assert!(f.end_s() <= 0.6 * duration + 0.1, "{f:?} in {duration}");
                assert!(f.for_s > 0.0, "{f:?}");
                if let Some(a) = f.agent {
                    assert!(usize::from(a) < agents);
                }
            }
            // At least one burst loses everything; the others keep at
            // most half.
            let bursts: Vec<_> = p
                .faults
                .iter()
                .filter(|f| f.kind == FaultKind::LossBurst)
                .collect();
            assert!(bursts.iter().any(|b| b.delivery == Some(0.0)));
            assert!(bursts.iter().all(|b| b.delivery.unwrap() < 0.5 + 1e-9));
            // With room enough, the durations are as drawn: the 0 %
            // burst lasts tens of seconds, the jump 30 s.
            if duration >= 1800.0 {
                let full = bursts.iter().find(|b| b.delivery == Some(0.0)).unwrap();
                assert!((30.0..=60.0).contains(&full.for_s), "{full:?}");
                assert_eq!(p.clock_jump().unwrap().1, CLOCK_JUMP_S);
                for (_, at, back) in p.kills() {
                    assert!((20.0..=60.0).contains(&(back - at)));
                }
            }
            // Two agents or more: the two kills hit different agents.
            let kills = p.kills();
            if agents >= 2 {
                assert_ne!(kills[0].0, kills[1].0);
            }
        }
    }
    // At the test's 600 s the full blackout still lasts tens of seconds.
    for seed in 0..50 {
        let p = CampaignPlan::generate(seed, 600.0, 6);
        let full = p
            .loss_windows()
            .into_iter()
            .find(|w| w.delivery == 0.0)
            .unwrap();
        assert!(full.until_s - full.from_s >= 30.0 - 1e-9, "{full:?}");
    }
}

#[test]
fn the_plan_converts_to_the_harness_parts() {
    let p = CampaignPlan::generate(4, 1800.0, 6);
    let windows = p.loss_windows();
    assert_eq!(windows.len(), 3);
    assert!(firmware_agent::loss::validate_windows(&windows).is_ok());
    assert_eq!(p.freezes().len(), 2);
    assert!(p.freezes().iter().all(|f| f.for_s > 0.0));
    assert_eq!(p.kills().len(), 2);
    let (at, by) = p.clock_jump().unwrap();
    assert!(at > 0.0 && by == CLOCK_JUMP_S);
    // The plan prints as JSON with every fault's kind.
    let v = serde_json::to_value(&p).unwrap();
    assert_eq!(v["faults"].as_array().unwrap().len(), 8);
    assert!(
        v["faults"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["kind"] == "clock_jump")
    );
}
