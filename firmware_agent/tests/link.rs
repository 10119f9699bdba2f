//! The Zenoh link over loopback: delivery, own echoes, liveliness, a
//! slow consumer, hostile input, key ownership, late listeners and gossip.
//!
//! Every session listens on `tcp/127.0.0.1:0` (the system picks a free
//! port, read back with `Link::locators`) and connects only where a test
//! says, so tests running in parallel never meet; each also uses its own
//! fleet id, so even if they did, they would not hear each other. To see
//! the latency and timing figures:
//!
//! ```text
//! cargo test -p firmware_agent --test link -- --nocapture
//! ```

use std::thread;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use firmware_agent::link::{Inbound, Link, LinkError, LinkSettings, Source, zenoh_config};
use proto::keys::{AgentTopic, Key, RobotTopic};
use proto::{AgentId, FleetId, MAX_ENCODED_LEN};
use zenoh::Wait;

const A: AgentId = 3;
const B: AgentId = 4;
const C: AgentId = 5;

fn listener_only() -> LinkSettings {
    LinkSettings::default()
}

fn connecting_to(locators: &[String]) -> LinkSettings {
    LinkSettings {
        connect: locators.to_vec(),
        ..LinkSettings::default()
    }
}

fn open(settings: &LinkSettings, fleet: FleetId, me: AgentId, ring: usize) -> Link {
    match Link::open(settings, fleet, me, thread::current(), ring) {
        Ok(link) => link,
        Err(e) => panic!("opening agent {me}: {e}"),
    }
}

fn intent(fleet: FleetId, id: AgentId) -> Key {
    Key::Agent {
        fleet,
        id,
        topic: AgentTopic::Intent,
    }
}

/// Waits (parked, as the agent's loop would) for an inbound frame that
/// `want` accepts, skipping the others; `None` at the deadline.
fn recv_until(
    link: &Link,
    within: Duration,
    mut want: impl FnMut(&Inbound) -> bool,
) -> Option<Inbound> {
    let deadline = Instant::now() + within;
    loop {
        while let Some(inbound) = link.try_recv() {
            if want(&inbound) {
                return Some(inbound);
            }
        }
        let now = Instant::now();
        if now >= deadline {
            return None;
        }
        thread::park_timeout(deadline - now);
    }
}

fn wait_peer_up(link: &Link, peer: AgentId, within: Duration) -> Duration {
    let start = Instant::now();
    match recv_until(link, within, |i| i.source == Source::PeerUp(peer)) {
        Some(_) => start.elapsed(),
        None => panic!("no PeerUp({peer}) within {within:?}"),
    }
}

fn unix_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// A listening and B connecting, each having seen the other come up (so
/// each knows the other's subscribers: they travel before the token).
fn pair(fleet: FleetId, b_ring: usize) -> (Link, Link) {
    let a = open(&listener_only(), fleet, A, 256);
    let b = open(&connecting_to(&a.locators()), fleet, B, b_ring);
    wait_peer_up(&b, A, Duration::from_secs(5));
    wait_peer_up(&a, B, Duration::from_secs(5));
    (a, b)
}

#[test]
fn config_is_loopback_only_and_errors_name_the_setting() {
    let c = match zenoh_config(&LinkSettings::default()) {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    };
    let get = |key: &str| c.get_json(key).unwrap_or_else(|e| panic!("{key}: {e}"));
    assert_eq!(get("mode"), r#""peer""#);
    assert_eq!(get("listen/endpoints"), r#"["tcp/127.0.0.1:0"]"#);
    assert_eq!(get("connect/endpoints"), "[]");
    assert_eq!(get("scouting/multicast/enabled"), "false");
    assert_eq!(get("transport/link/tx/lease"), "1000");
    assert_eq!(get("transport/link/tx/keep_alive"), "4");

    let bad = LinkSettings {
        connect: vec!["tcp/127.0.0.1:7447".into(), "quic/127.0.0.1:7447".into()],
        ..LinkSettings::default()
    };
    match zenoh_config(&bad) {
        Err(LinkError::Config { setting, .. }) => {
            assert!(setting.contains("connect/endpoints[1]"), "{setting}");
            assert!(setting.contains("quic/127.0.0.1:7447"), "{setting}");
        }
        other => panic!("expected a config error, got {other:?}"),
    }
    let garbage = LinkSettings {
        listen: vec!["no slash here".into()],
        ..LinkSettings::default()
    };
    assert!(matches!(
        zenoh_config(&garbage),
        Err(LinkError::Config { setting, .. }) if setting.contains("no slash here")
    ));
    let short_lease = LinkSettings {
        lease_ms: 5,
        ..LinkSettings::default()
    };
    assert!(matches!(
        zenoh_config(&short_lease),
        Err(LinkError::Config { setting, .. }) if setting == "lease_ms"
    ));
    assert!(matches!(
        Link::open(&LinkSettings::default(), 1, A, thread::current(), 0),
        Err(LinkError::Config { setting, .. }) if setting == "peer_ring"
    ));

    // Settings files round-trip, and a misspelt field is refused.
    let text = serde_json::to_string(&LinkSettings::default()).unwrap_or_default();
    let back: LinkSettings = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back, LinkSettings::default());
    assert!(
        serde_json::from_str::<LinkSettings>(r#"{"listen":[],"connect":[],"lease":1}"#).is_err()
    );
}

#[test]
fn a_frame_reaches_the_peer_and_not_its_sender() {
    let fleet = 101;
    let (a, b) = pair(fleet, 256);
    let locators = a.locators();
    assert!(
        locators.iter().all(|l| l.starts_with("tcp/127.0.0.1:")),
        "{locators:?}"
    );

    let frame: Vec<u8> = (0..200u8).collect();
    let before = unix_now_ns();
    if let Err(e) = a.publish(&intent(fleet, A), &frame) {
        panic!("{e}");
    }
    let got = recv_until(&b, Duration::from_secs(2), |i| {
        matches!(i.source, Source::Peer { .. })
    });
    let Some(got) = got else {
        panic!("B received nothing")
    };
    assert_eq!(
        got.source,
        Source::Peer {
            from: A,
            topic: AgentTopic::Intent
        }
    );
    assert_eq!(got.frame(), &frame[..]);
    let sent = got
        .sent_unix_ns
        .unwrap_or_else(|| panic!("no sender timestamp"));
    assert!(sent + 1_000_000 >= before && sent <= unix_now_ns() + 1_000_000);

    // A hears its own publication only as a counted echo.
    let deadline = Instant::now() + Duration::from_secs(1);
    while a.stats().own_echo == 0 && Instant::now() < deadline {
        thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(a.stats().own_echo, 1);
    while let Some(i) = a.try_recv() {
        assert!(
            !matches!(i.source, Source::Peer { from: A, .. }),
            "{:?}",
            i.source
        );
    }
    assert_eq!(b.stats().own_echo, 0);
    assert_eq!(b.stats().ring_overflow, 0);
}

#[test]
fn closing_a_peer_is_seen_within_a_second() {
    let fleet = 102;
    let (a, b) = pair(fleet, 256);
    let start = Instant::now();
    if let Err(e) = a.close() {
        panic!("{e}");
    }
    let down = recv_until(&b, Duration::from_secs(1), |i| {
        i.source == Source::PeerDown(A)
    });
    assert!(down.is_some(), "no PeerDown({A}) within 1 s");
    eprintln!("PeerDown after close: {:?}", start.elapsed());
}

#[test]
fn a_burst_into_an_undrained_ring_neither_blocks_nor_stalls() {
    let fleet = 103;
    let (a, b) = pair(fleet, 8);
    let frame = [7u8; 64];
    let start = Instant::now();
    let mut slowest = Duration::ZERO;
    for _ in 0..2000 {
        let t = Instant::now();
        if let Err(e) = a.publish(&intent(fleet, A), &frame) {
            panic!("{e}");
        }
        slowest = slowest.max(t.elapsed());
    }
    let burst = start.elapsed();
    eprintln!("burst of 2000 publishes: {burst:?}, slowest publish {slowest:?}");
    assert!(
        slowest < Duration::from_millis(100),
        "a publish took {slowest:?}"
    );

    let deadline = Instant::now() + Duration::from_secs(2);
    while b.stats().ring_overflow == 0 && Instant::now() < deadline {
        thread::sleep(Duration::from_millis(5));
    }
    // Let the tail of the burst land before draining.
    thread::sleep(Duration::from_millis(200));
    let overflow = b.stats().ring_overflow;
    assert!(overflow > 0, "{:?}", b.stats());
    let mut drained = 0;
    while b.try_recv().is_some() {
        drained += 1;
    }
    eprintln!("ring of 8: overflow {overflow}, drained {drained}");
    assert!(drained <= 8 + 1, "drained {drained}");

    let fresh = [9u8; 16];
    if let Err(e) = a.publish(&intent(fleet, A), &fresh) {
        panic!("{e}");
    }
    let got = recv_until(&b, Duration::from_secs(1), |i| i.frame() == fresh);
    assert!(got.is_some(), "the session stalled after the burst");
}

#[test]
fn oversized_and_foreign_frames_are_counted_not_delivered() {
    let fleet = 104;
    let b = open(&listener_only(), fleet, B, 256);
    let raw_settings = LinkSettings {
        listen: Vec::new(),
        ..connecting_to(&b.locators())
    };
    let config = zenoh_config(&raw_settings).unwrap_or_else(|e| panic!("{e}"));
    let raw = zenoh::open(config)
        .wait()
        .unwrap_or_else(|e| panic!("raw session: {e}"));
    // A token of its own, so B tells us when the raw session is connected.
    let _token = raw
        .liveliness()
        .declare_token(format!("magec/{fleet}/alive/1"))
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    wait_peer_up(&b, 1, Duration::from_secs(5));

    let put = |key: String, bytes: Vec<u8>| {
        raw.put(key, bytes)
            .wait()
            .unwrap_or_else(|e| panic!("raw put: {e}"))
    };
    put(format!("magec/{fleet}/agent/1/intent"), vec![1; 5000]);
    put(
        format!("magec/{fleet}/agent/1/intent"),
        vec![1; MAX_ENCODED_LEN + 1],
    );
    put(format!("magec/{fleet}/agent/1/gossip"), vec![2; 10]);
    put(format!("magec/{fleet}/agent/01/intent"), vec![2; 10]);
    put(format!("magec/{fleet}/agent/1/intent"), vec![3; 10]);

    // Same session, same reliable link: in order, so the sentinel comes
    // after every frame before it has been judged.
    let got = recv_until(&b, Duration::from_secs(2), |i| {
        matches!(i.source, Source::Peer { .. })
    });
    let Some(got) = got else {
        panic!("the sentinel never arrived")
    };
    assert_eq!(got.frame(), [3; 10]);
    assert_eq!(
        got.source,
        Source::Peer {
            from: 1,
            topic: AgentTopic::Intent
        }
    );
    let stats = b.stats();
    assert_eq!(stats.oversized, 2, "{stats:?}");
    assert_eq!(stats.foreign_keys, 2, "{stats:?}");
    assert!(b.try_recv().is_none());

    // A frame exactly at the limit passes.
    put(
        format!("magec/{fleet}/agent/1/intent"),
        vec![4; MAX_ENCODED_LEN],
    );
    let got = recv_until(&b, Duration::from_secs(2), |_| true);
    assert_eq!(got.map(|i| i.len), Some(MAX_ENCODED_LEN));
    let _ = raw.close().wait();
}

#[test]
fn only_own_keys_can_be_published() {
    let fleet = 105;
    let a = open(&listener_only(), fleet, A, 16);
    let refused = [
        intent(fleet, B),
        intent(fleet + 1, A),
        Key::Robot {
            fleet,
            id: A,
            topic: RobotTopic::Pose,
        },
        Key::Robot {
            fleet,
            id: B,
            topic: RobotTopic::Goal,
        },
        Key::Clock { fleet },
        Key::Alive { fleet, id: A },
        Key::Telemetry { fleet, id: B },
    ];
    for key in refused {
        assert!(
            matches!(a.publish(&key, b"x"), Err(LinkError::NotOwnKey(_))),
            "{key:?}"
        );
    }
    let own = AgentTopic::ALL
        .map(|topic| Key::Agent {
            fleet,
            id: A,
            topic,
        })
        .into_iter()
        .chain([
            Key::Robot {
                fleet,
                id: A,
                topic: RobotTopic::Goal,
            },
            Key::Telemetry { fleet, id: A },
        ]);
    for key in own {
        assert!(a.publish(&key, b"x").is_ok(), "{key:?}");
    }
    assert!(matches!(
        a.publish(&intent(fleet, A), &[0; MAX_ENCODED_LEN + 1]),
        Err(LinkError::Oversized { .. })
    ));
}

#[test]
fn robot_and_clock_frames_arrive_on_the_control_ring() {
    let fleet = 106;
    let a = open(&listener_only(), fleet, A, 16);
    let base_config = zenoh_config(&connecting_to(&a.locators())).unwrap_or_else(|e| panic!("{e}"));
    let base = zenoh::open(base_config)
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    let _token = base
        .liveliness()
        .declare_token(format!("magec/{fleet}/alive/900"))
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    wait_peer_up(&a, 900, Duration::from_secs(5));
    for (tail, byte) in [
        (format!("robot/{A}/pose"), 1u8),
        (format!("robot/{A}/sense"), 2),
        ("clock".to_owned(), 3),
        (format!("robot/{B}/pose"), 4), // another robot's: not subscribed
    ] {
        base.put(format!("magec/{fleet}/{tail}"), vec![byte; 4])
            .wait()
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let mut seen = Vec::new();
    while let Some(i) = recv_until(&a, Duration::from_millis(500), |_| true) {
        seen.push((i.source, i.frame()[0]));
    }
    assert_eq!(
        seen,
        [(Source::Pose, 1), (Source::Sense, 2), (Source::Clock, 3)]
    );
    let _ = base.close().wait();
}

#[test]
fn one_way_latency_of_2000_frames() {
    let fleet = 107;
    let (a, b) = pair(fleet, 4096);
    const N: usize = 2000;
    let sender = thread::spawn(move || {
        for n in 0..N {
            let mut frame = [0u8; 64];
            frame[..8].copy_from_slice(&(n as u64).to_le_bytes());
            if let Err(e) = a.publish(&intent(fleet, A), &frame) {
                panic!("{e}");
            }
            thread::sleep(Duration::from_micros(200));
        }
        a
    });
    let mut latencies_ns = Vec::with_capacity(N);
    let deadline = Duration::from_secs(10);
    let start = Instant::now();
    while latencies_ns.len() < N && start.elapsed() < deadline {
        let Some(i) = recv_until(&b, Duration::from_millis(500), |i| {
            matches!(i.source, Source::Peer { .. })
        }) else {
            break;
        };
        let now = unix_now_ns();
        if let Some(sent) = i.sent_unix_ns {
            latencies_ns.push(now.saturating_sub(sent));
        }
    }
    let a = sender.join().unwrap_or_else(|_| panic!("sender panicked"));
    latencies_ns.sort_unstable();
    let at = |q: f64| latencies_ns[((latencies_ns.len() - 1) as f64 * q) as usize] as f64 / 1e3;
    assert!(!latencies_ns.is_empty());
    eprintln!(
        "one-way latency A->B over loopback, {} of {N} frames (64 B, 200 us apart, reliable, \
         receiver parked): p50 {:.0} us, p90 {:.0} us, p99 {:.0} us, max {:.0} us; \
         B stats {:?}",
        latencies_ns.len(),
        at(0.5),
        at(0.9),
        at(0.99),
        at(1.0),
        b.stats()
    );
    // Reliable frames should all arrive; allow a rare loss to a starved
    // sender (congestion control drops after 1 ms without a free batch),
    // which is not what this test measures.
    assert!(
        latencies_ns.len() >= N * 99 / 100,
        "{} of {N} frames lost",
        N - latencies_ns.len()
    );
    drop(a);
}

/// B connects to a port where nothing listens yet; A starts listening there
/// afterwards. `open` must not wait for the peer, and Zenoh's background
/// retry (1 s, then doubling up to 4 s) must find it.
#[test]
fn connecting_before_the_listener_exists() {
    let fleet = 108;
    let port = {
        let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
        probe.local_addr().map(|a| a.port()).unwrap_or(0)
    };
    assert_ne!(port, 0);
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let start = Instant::now();
    let b = open(
        &connecting_to(std::slice::from_ref(&endpoint)),
        fleet,
        B,
        16,
    );
    let opened = start.elapsed();
    thread::sleep(Duration::from_millis(300));
    let a_settings = LinkSettings {
        listen: vec![endpoint],
        ..LinkSettings::default()
    };
    let a = open(&a_settings, fleet, A, 16);
    let up = wait_peer_up(&b, A, Duration::from_secs(8));
    eprintln!(
        "connect before listen: B's open returned after {opened:?}; B saw PeerUp({A}) {up:?} \
         after A started listening ({:?} after B opened)",
        start.elapsed()
    );
    assert!(
        opened < Duration::from_millis(500),
        "open waited {opened:?}"
    );
    drop(a);
}

/// A listens; B and C listen on ports of their own and connect only to A.
/// Does gossip connect B and C directly, so that B's frames still reach C
/// once A is gone?
#[test]
fn gossip_meshes_peers_that_share_one_listener() {
    let fleet = 109;
    let a = open(&listener_only(), fleet, A, 64);
    let b = open(&connecting_to(&a.locators()), fleet, B, 64);
    let c = open(&connecting_to(&a.locators()), fleet, C, 64);
    wait_peer_up(&c, B, Duration::from_secs(5));
    wait_peer_up(&b, C, Duration::from_secs(5));
    // Give gossip a moment beyond the first sighting.
    let start = Instant::now();
    while (b.direct_peers() < 2 || c.direct_peers() < 2) && start.elapsed() < Duration::from_secs(3)
    {
        thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "gossip: direct peers after {:?}: A {}, B {}, C {}",
        start.elapsed(),
        a.direct_peers(),
        b.direct_peers(),
        c.direct_peers()
    );
    if let Err(e) = a.close() {
        panic!("{e}");
    }
    assert!(
        recv_until(&c, Duration::from_secs(1), |i| i.source
            == Source::PeerDown(A))
        .is_some()
    );
    thread::sleep(Duration::from_millis(50));
    let frame = [42u8; 12];
    if let Err(e) = b.publish(&intent(fleet, B), &frame) {
        panic!("{e}");
    }
    let got = recv_until(&c, Duration::from_secs(1), |i| {
        i.source
            == Source::Peer {
                from: B,
                topic: AgentTopic::Intent,
            }
    });
    eprintln!(
        "gossip: after A closed, B's frame {} C; direct peers now: B {}, C {}",
        if got.is_some() {
            "reached"
        } else {
            "did NOT reach"
        },
        b.direct_peers(),
        c.direct_peers()
    );
    assert_eq!(got.map(|i| i.frame().to_vec()), Some(frame.to_vec()));
}

/// A peer already up when we open is reported by the liveliness history;
/// it may be reported twice (history and the live declaration can both
/// arrive), which is why `PeerUp` is documented as idempotent.
#[test]
fn liveliness_history_reports_peers_already_up() {
    let fleet = 110;
    let a = open(&listener_only(), fleet, A, 16);
    thread::sleep(Duration::from_millis(100));
    let start = Instant::now();
    let b = open(&connecting_to(&a.locators()), fleet, B, 16);
    let opened = start.elapsed();
    let first = wait_peer_up(&b, A, Duration::from_secs(5));
    let mut ups = 1;
    while recv_until(&b, Duration::from_millis(300), |i| {
        i.source == Source::PeerUp(A)
    })
    .is_some()
    {
        ups += 1;
    }
    eprintln!(
        "history: B saw PeerUp({A}) {:?} after opening ({first:?} after open returned), \
         {ups} time(s) in all",
        first + opened
    );
    assert!(ups >= 1);
}

/// A listen port already taken fails `open` with an error naming it, rather
/// than falling back to some other port or interface.
#[test]
fn a_taken_listen_port_is_an_error_naming_it() {
    let fleet = 111;
    let a = open(&listener_only(), fleet, A, 16);
    let taken = a.locators();
    let settings = LinkSettings {
        listen: taken.clone(),
        ..LinkSettings::default()
    };
    match Link::open(&settings, fleet, B, thread::current(), 16) {
        Err(LinkError::Zenoh(message)) => {
            eprintln!("taken port: {message}");
            let port = taken[0].rsplit(':').next().unwrap_or_default();
            assert!(message.contains(port), "{message}");
        }
        Err(e) => panic!("unexpected error: {e}"),
        Ok(_) => panic!("opened a second listener on {taken:?}"),
    }
}
