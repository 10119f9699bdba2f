//! The configurations of `docs/deployment.md` themselves, as a user would
//! copy them: the router's (its ACL loaded and enforced), the agent's
//! `link` section, and the openssl commands (where `openssl` is installed).

use super::*;

/// The deployment guide, read at compile time so that editing it rebuilds
/// this test.
const DEPLOYMENT_MD: &str = include_str!("../../../docs/deployment.md");

/// The fenced block of `lang` that follows `<!-- tls.rs: NAME -->` in
/// the deployment guide.
fn doc_block(name: &str, lang: &str) -> &'static str {
    let marker = format!("<!-- tls.rs: {name} -->");
    let at = DEPLOYMENT_MD
        .find(&marker)
        .unwrap_or_else(|| panic!("docs/deployment.md has no {marker}"));
    let rest = &DEPLOYMENT_MD[at + marker.len()..];
    let fence = format!("```{lang}\n");
    let start = rest
        .find(&fence)
        .unwrap_or_else(|| panic!("no ```{lang} block after {marker}"))
        + fence.len();
    let len = rest[start..]
        .find("\n```")
        .unwrap_or_else(|| panic!("unterminated block after {marker}"));
    &rest[start..start + len + 1]
}

/// A raw Zenoh client session of the router at `at`, with `tls`.
fn raw_client(tls: &TlsSettings, at: &[String]) -> zenoh::Session {
    let settings = LinkSettings {
        listen: Vec::new(),
        connect: at.to_vec(),
        tls: Some(tls.clone()),
        mode: LinkMode::Client,
        ..LinkSettings::default()
    };
    let config = zenoh_config(&settings).unwrap_or_else(|e| panic!("{e}"));
    zenoh::open(config)
        .wait()
        .unwrap_or_else(|e| panic!("raw client: {e}"))
}

/// A subscriber on `key` of `session` that counts what it receives and
/// keeps the first byte of each payload.
fn listen_raw(
    session: &zenoh::Session,
    key: String,
) -> (
    zenoh::pubsub::Subscriber<()>,
    std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
) {
    let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink = std::sync::Arc::clone(&got);
    let subscriber = session
        .declare_subscriber(key)
        .callback(move |sample| {
            let first = sample.payload().to_bytes().first().copied().unwrap_or(0);
            if let Ok(mut v) = sink.lock() {
                v.push(first);
            }
        })
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    (subscriber, got)
}

fn wait_for(what: &str, within: Duration, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + within;
    while !done() {
        assert!(Instant::now() < deadline, "{what}: not within {within:?}");
        thread::sleep(Duration::from_millis(10));
    }
}

/// `docs/deployment.md`'s router: TLS with mTLS and the access-control
/// list, loaded as written (its address and certificate directory
/// swapped for loopback and a temporary one). Agents 0 and 1 are its
/// clients, as the guide's agent configuration says, and so are robot
/// 1's bridge and the monitoring station. Frames, liveliness, pose,
/// goals and telemetry flow; a session holding agent 0's certificate
/// cannot publish, or declare itself alive, as agent 2, nor publish
/// robot 1's pose or the clock; the monitor cannot publish at all.
#[test]
fn the_documented_router_enforces_tls_and_the_acl() {
    let fleet: FleetId = 1; // the guide's
    let pki = Pki::new("router", "test fleet CA");
    pki.issue("magec-router", "magec-router", &["127.0.0.1", "localhost"]);
    let agent0 = pki.agent("magec-1-agent-0");
    let agent1 = pki.agent("magec-1-agent-1");
    let base1 = pki.agent("magec-1-base-1");
    let monitor_tls = pki.agent("magec-1-monitor");

    let dir = format!("{}/", pki.dir.path().display());
    let text = doc_block("router-config", "json5")
        .replace("/etc/magec/tls/", &dir)
        .replace("tls/10.42.0.1:7447", "tls/127.0.0.1:0");
    let config = zenoh::Config::from_json5(&text)
        .unwrap_or_else(|e| panic!("the guide's router config: {e}"));
    let router = zenoh::open(config)
        .wait()
        .unwrap_or_else(|e| panic!("opening the guide's router: {e}"));
    let at: Vec<String> = router
        .info()
        .locators()
        .wait()
        .iter()
        .map(|l| l.to_string())
        .collect();
    assert!(at.iter().all(|l| l.starts_with("tls/127.0.0.1:")), "{at:?}");

    let client = |tls: &TlsSettings| LinkSettings {
        listen: Vec::new(),
        connect: at.clone(),
        tls: Some(tls.clone()),
        mode: LinkMode::Client,
        ..LinkSettings::default()
    };
    let start = Instant::now();
    let a = open(&client(&agent0), fleet, 0);
    let b = open(&client(&agent1), fleet, 1);
    let up = wait_peer_up(&b, 0, Duration::from_secs(5));
    wait_peer_up(&a, 1, Duration::from_secs(5));
    assert!(
        delivered(&a, &b, fleet, 0, Duration::from_secs(2)),
        "0 -> 1"
    );
    assert!(
        delivered(&b, &a, fleet, 1, Duration::from_secs(2)),
        "1 -> 0"
    );
    eprintln!(
        "router: agent 1 saw PeerUp(0) {up:?} after opening; both ways delivered {:?} \
         after the agents opened",
        start.elapsed()
    );

    // Robot 1's bridge: pose to agent 1, goal back.
    let base = raw_client(&base1, &at);
    let (_goal_sub, goals) = listen_raw(&base, format!("magec/{fleet}/robot/1/goal"));
    let goal = Key::Robot {
        fleet,
        id: 1,
        topic: proto::keys::RobotTopic::Goal,
    };
    wait_for("a goal at the bridge", Duration::from_secs(3), || {
        if let Err(e) = b.publish(&goal, &[7; 8]) {
            panic!("{e}");
        }
        thread::sleep(Duration::from_millis(50));
        goals.lock().is_ok_and(|g| g.contains(&7))
    });
    wait_for("a pose at agent 1", Duration::from_secs(3), || {
        base.put(format!("magec/{fleet}/robot/1/pose"), vec![8; 8])
            .wait()
            .unwrap_or_else(|e| panic!("{e}"));
        recv_until(&b, Duration::from_millis(50), |i| i.source == Source::Pose).is_some()
    });

    // The monitor hears telemetry and can say nothing.
    let monitor = raw_client(&monitor_tls, &at);
    let (_telemetry_sub, telemetry) = listen_raw(&monitor, format!("magec/{fleet}/telemetry/*"));
    wait_for("telemetry at the monitor", Duration::from_secs(3), || {
        if let Err(e) = a.publish(&Key::Telemetry { fleet, id: 0 }, b"{}") {
            panic!("{e}");
        }
        thread::sleep(Duration::from_millis(50));
        telemetry.lock().is_ok_and(|t| !t.is_empty())
    });
    monitor
        .put(format!("magec/{fleet}/agent/2/intent"), vec![5; 8])
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));

    // Agent 0's certificate, used by a session of its own.
    let impostor = raw_client(&agent0, &at);
    let _forged = impostor
        .liveliness()
        .declare_token(format!("magec/{fleet}/alive/2"))
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    // Once agent 1 hears this session, the router has routes for it.
    let (_probe_sub, probe) = listen_raw(&impostor, format!("magec/{fleet}/agent/1/state"));
    wait_for("the impostor's session", Duration::from_secs(3), || {
        if let Err(e) = b.publish(
            &Key::Agent {
                fleet,
                id: 1,
                topic: AgentTopic::State,
            },
            &[6; 8],
        ) {
            panic!("{e}");
        }
        thread::sleep(Duration::from_millis(50));
        probe.lock().is_ok_and(|p| !p.is_empty())
    });
    let put = |key: String, byte: u8| {
        impostor
            .put(key, vec![byte; 8])
            .wait()
            .unwrap_or_else(|e| panic!("{e}"))
    };
    put(format!("magec/{fleet}/agent/2/intent"), 1);
    put(format!("magec/{fleet}/agent/2/visit"), 2);
    put(format!("magec/{fleet}/robot/1/pose"), 3);
    put(format!("magec/{fleet}/clock"), 4);
    // Same session and link, so in order: the sentinel comes after the
    // forgeries have been judged.
    put(format!("magec/{fleet}/agent/0/intent"), 9);
    let mut seen = Vec::new();
    let sentinel = recv_until(&b, Duration::from_secs(3), |i| {
        seen.push((i.source, i.frame().first().copied()));
        i.frame() == [9; 8]
    });
    thread::sleep(Duration::from_millis(300));
    while let Some(i) = b.try_recv() {
        seen.push((i.source, i.frame().first().copied()));
    }
    eprintln!("router: agent 1 received, after the forgeries, {seen:?}");
    assert!(
        sentinel.is_some(),
        "the impostor's own-key frame did not arrive"
    );
    let forged: Vec<_> = seen
        .iter()
        .filter(|(source, byte)| {
            matches!(source, Source::Peer { from: 2, .. } | Source::PeerUp(2))
                || matches!(source, Source::Pose | Source::Clock)
                || matches!(byte, Some(1..=5))
        })
        .collect();
    assert!(forged.is_empty(), "forgeries got through: {forged:?}");
    for session in [impostor, monitor, base] {
        let _ = session.close().wait();
    }
    drop((a, b));
    let _ = router.close().wait();
}

/// The agent configuration in the guide: its `link` section is valid
/// [`LinkSettings`] (and maps onto Zenoh once its files exist), and its
/// `fleet_key` is 64 hex digits.
#[test]
fn the_documented_agent_config_parses() {
    let doc: serde_json::Value = serde_json::from_str(doc_block("agent-config", "json"))
        .unwrap_or_else(|e| panic!("the guide's agent config: {e}"));
    let key = doc["fleet_key"].as_str().unwrap_or_default();
    assert!(
        key.len() == 64 && key.bytes().all(|b| b.is_ascii_hexdigit()),
        "fleet_key {key:?}"
    );
    let link: LinkSettings = serde_json::from_value(doc["link"].clone())
        .unwrap_or_else(|e| panic!("the guide's link section: {e}"));
    let Some(tls) = link.tls.clone() else {
        panic!("no tls in the guide's link section")
    };
    assert!(tls.mutual && tls.verify_name_on_connect);
    // With its files in place, zenoh_config takes it.
    let pki = Pki::new("agent-doc", "test fleet CA");
    let here = pki.agent("agent");
    let moved = LinkSettings {
        tls: Some(here),
        ..link.clone()
    };
    zenoh_config(&moved).unwrap_or_else(|e| panic!("{e}"));
    // As written (the files are not here) it fails on the CA, by name.
    assert!(matches!(
        zenoh_config(&link),
        Err(LinkError::TlsFile {
            setting: "tls.root_ca",
            ..
        })
    ));
}

/// The guide's openssl commands, run as written where openssl is
/// installed: the CA and certificates they make carry two agents over
/// mutual TLS. (They name the guide's addresses, not 127.0.0.1, so the
/// name check is off here; the tests above cover it.)
#[test]
fn the_documented_openssl_commands_make_working_certificates() {
    let available = Command::new("openssl")
        .arg("version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !available {
        eprintln!("openssl not installed: the guide's commands were not run");
        return;
    }
    let dir = Dir::new("openssl");
    let script = dir.write(
        "make-certificates.sh",
        doc_block("make-certificates", "sh"),
        false,
    );
    let out = Command::new("bash")
        .arg(&script)
        .current_dir(dir.path())
        .output()
        .unwrap_or_else(|e| panic!("bash: {e}"));
    assert!(
        out.status.success(),
        "the guide's commands failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fleet = 205;
    let lax = |name: &str| TlsSettings {
        verify_name_on_connect: false,
        ..tls_settings(dir.path(), name)
    };
    let a = open(&listening(&lax("magec-1-agent-0")), fleet, A);
    let b = open(
        &connecting(&lax("magec-1-agent-1"), &a.locators()),
        fleet,
        B,
    );
    wait_peer_up(&b, A, Duration::from_secs(5));
    assert!(delivered(&a, &b, fleet, A, Duration::from_secs(2)));
}
