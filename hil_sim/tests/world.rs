//! Behaviour of the event-driven world: exact arrival times, attrition, the
//! lossy bus, the observation radius and the two ways of averaging idleness.

use std::sync::{Arc, Mutex};

use firmware_agent::map::{Map, shipped};
use firmware_agent::strategy::{self, Context, FleetPlan, MessageContext, Strategy, StrategyKind};
use hil_sim::faults::LossModel;
use hil_sim::world::{Start, World, WorldConfig};
use nalgebra::Point2;
use proto::{AgentId, Body, NodeId};

/// Per decision: time, node, visible nodes, visible peers.
type Log = Arc<Mutex<Vec<(f64, NodeId, usize, usize)>>>;
type Probes = (Vec<Box<dyn Strategy>>, Vec<Log>, Arc<Mutex<u64>>);

/// Always takes its first neighbour and logs what it is shown.
struct Probe {
    log: Log,
    chatty: bool,
    outbox: Option<Body>,
    received: Arc<Mutex<u64>>,
}

impl Strategy for Probe {
    fn name(&self) -> &'static str {
        "probe"
    }
    fn decide(&mut self, ctx: &Context) -> NodeId {
        let (mut nodes, mut peers) = (0, 0);
        ctx.perception.visible_nodes(&mut |_, _| nodes += 1);
        ctx.perception.visible_peers(&mut |_, _| peers += 1);
        self.log
            .lock()
            .unwrap()
            .push((ctx.now, ctx.node, nodes, peers));
        if self.chatty {
            self.outbox = Some(Body::Visit {
                node: ctx.node,
                time_s: ctx.now,
            });
        }
        ctx.map.neighbours(ctx.node)[0]
    }
    fn on_message(&mut self, _ctx: &MessageContext, _from: AgentId, _body: &Body) -> bool {
        *self.received.lock().unwrap() += 1;
        true
    }
    fn poll_outbox(&mut self) -> Option<Body> {
        self.outbox.take()
    }
}

/// Two nodes 10 m apart.
fn segment() -> Map {
    Map::new(
        "segment",
        vec![Point2::new(0.0, 0.0), Point2::new(10.0, 0.0)],
        &[vec![1], vec![0]],
    )
    .unwrap()
}

fn probes(n: usize, chatty: bool) -> Probes {
    let received = Arc::new(Mutex::new(0));
    let logs: Vec<Log> = (0..n).map(|_| Arc::default()).collect();
    let s = logs
        .iter()
        .map(|log| {
            Box::new(Probe {
                log: log.clone(),
                chatty,
                outbox: None,
                received: received.clone(),
            }) as Box<dyn Strategy>
        })
        .collect();
    (s, logs, received)
}

#[test]
fn robots_arrive_at_exact_times() {
    let map = segment();
    let (s, logs, _) = probes(1, false);
    let cfg = WorldConfig {
        speed_mps: 2.0,
        ..Default::default()
    };
    let robots = vec![Start::AtNode(0)].into_iter().zip(s).collect();
    let summary = World::new(&map, cfg, robots).run(20.0);
    let times: Vec<f64> = logs[0].lock().unwrap().iter().map(|e| e.0).collect();
    // 10 m at 2 m/s: a decision every 5 s, starting at t = 0.
    assert_eq!(times, vec![0.0, 5.0, 10.0, 15.0, 20.0]);
    assert_eq!(summary.decisions, 5);
    // Node 1 is visited at 5 and 15, node 0 at 0, 10 and 20: intervals of 10 s.
    assert_eq!(summary.idleness.mean_interval_s, 10.0);
    assert_eq!(summary.idleness.worst_idleness_s, 10.0);
    // Node 0's idleness is a 10 s sawtooth (mean 5 s); node 1's rises to 5 s,
    // then saws at 10 s, then rises to 5 s again (area 75 s², mean 3.75 s).
    assert!(
        (summary.idleness.avg_idleness_s - 4.375).abs() < 1e-12,
        "{}",
        summary.idleness.avg_idleness_s
    );
}

#[test]
fn attrition_removes_the_lowest_id_robot_at_the_given_times() {
    let map = shipped("cumberland").unwrap();
    let plan = FleetPlan::new(&map, (0..6u16).map(|i| i * 5).collect());
    let robots = (0..6)
        .map(|i| {
            (
                Start::AtNode(i * 5),
                strategy::build(StrategyKind::Cr, &map, &plan, i, i as u64).unwrap(),
            )
        })
        .collect();
    let cfg = WorldConfig {
        attrition_s: vec![1100.0, 300.0],
        record_series: true,
        ..Default::default()
    };
    let mut world = World::new(&map, cfg, robots);
    let summary = world.run(1800.0);
    assert_eq!(summary.agents_lost, 2);
    let series = world.take_series();
    let alive = |t: usize| series[t].agents_alive;
    assert_eq!(
        (
            alive(299),
            alive(301),
            alive(1099),
            alive(1101),
            alive(1800)
        ),
        (6, 5, 5, 4, 4)
    );
}

#[test]
fn the_bus_counts_and_loses_messages_per_receiver() {
    let map = shipped("grid").unwrap();
    for delivery in [0.0, 0.3, 1.0] {
        let (s, logs, received) = probes(4, true);
        let cfg = WorldConfig {
            loss: LossModel::Bernoulli { delivery },
            ..Default::default()
        };
        let robots = [0, 6, 12, 18]
            .map(Start::AtNode)
            .into_iter()
            .zip(s)
            .collect();
        let summary = World::new(&map, cfg, robots).run(2000.0);
        let decisions: u64 = logs.iter().map(|l| l.lock().unwrap().len() as u64).sum();
        assert_eq!(
            summary.messages_sent,
            decisions * 3,
            "one copy per other robot"
        );
        assert_eq!(summary.messages_delivered, *received.lock().unwrap());
        assert_eq!(
            summary.messages_sent,
            summary.messages_delivered + summary.messages_dropped
        );
        let got = summary.messages_delivered as f64 / summary.messages_sent as f64;
        assert!(
            (got - delivery).abs() < 0.05,
            "asked {delivery}, delivered {got}"
        );
    }
}

#[test]
fn the_observation_radius_limits_what_a_robot_sees() {
    let map = shipped("cumberland").unwrap();
    for (radius, all) in [(0.0, false), (10.0, false), (f64::INFINITY, true)] {
        let (s, logs, _) = probes(2, false);
        let cfg = WorldConfig {
            obs_radius_m: radius,
            ..Default::default()
        };
        let robots = [0, 39].map(Start::AtNode).into_iter().zip(s).collect();
        World::new(&map, cfg, robots).run(200.0);
        for log in &logs {
            for &(_, _, nodes, peers) in log.lock().unwrap().iter() {
                if all {
                    assert_eq!((nodes, peers), (40, 1));
                } else {
                    assert!((1..40).contains(&nodes), "radius {radius}: {nodes} nodes");
                }
                if radius == 0.0 {
                    assert_eq!((nodes, peers), (1, 0), "only the node it stands on");
                }
            }
        }
    }
}

#[test]
fn exact_and_sampled_idleness_agree() {
    let map = shipped("cumberland").unwrap();
    let plan = FleetPlan::new(&map, (0..6u16).map(|i| i * 6).collect());
    for k in StrategyKind::CLASSIC {
        let robots = (0..6)
            .map(|i| {
                (
                    Start::AtNode(i * 6),
                    strategy::build(k, &map, &plan, i, i as u64).unwrap(),
                )
            })
            .collect();
        let s = World::new(&map, WorldConfig::default(), robots).run(1800.0);
        let (exact, sampled) = (s.idleness.avg_idleness_s, s.idleness.avg_idleness_sampled_s);
        assert!(
            (exact - sampled).abs() < 0.005 * exact,
            "{k}: {exact} vs {sampled}"
        );
    }
}

#[test]
fn an_external_brain_is_asked_and_sees_the_reward_terms() {
    use hil_sim::world::Brain;
    let map = segment();
    let cfg = WorldConfig {
        speed_mps: 2.0,
        ..Default::default()
    };
    let mut w = World::new(&map, cfg, vec![(Start::AtNode(0), Brain::External)]);
    assert_eq!(w.advance(20.0), Some(0));
    assert_eq!((w.now(), w.node_of(0)), (0.0, 0));
    assert_eq!(w.advance(20.0), Some(0), "time stands still until resolved");
    w.resolve(
        0,
        1,
        [Body::Visit {
            node: 0,
            time_s: 0.0,
        }],
    );
    assert_eq!(w.advance(20.0), Some(0));
    let a = w.arrival(0);
    // At t = 5: node 1 idle since 0 (5 s), node 0 visited at 0 (5 s).
    assert_eq!(
        (a.node, a.t_s, a.idleness_s, a.mean_idleness_s),
        (1, 5.0, 5.0, 5.0)
    );
    assert_eq!(w.belief(0).last_visit(1), 5.0);
    w.resolve(0, 0, []);
    assert_eq!(w.advance(20.0), Some(0));
    let a = w.arrival(0);
    // At t = 10: node 0 idle 10 s, node 1 idle 5 s.
    assert_eq!((a.node, a.idleness_s, a.mean_idleness_s), (0, 10.0, 7.5));
    w.resolve(0, 1, []);
    // Nobody else needs a decision before 12 s.
    assert_eq!(w.advance(12.0), None);
    assert_eq!(w.now(), 12.0);
    assert_eq!(w.location(0), (0, 1, 0.4), "2 s into a 5 s edge");
}
