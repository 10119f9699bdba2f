//! The Zenoh link over TLS on loopback: mutual TLS between two agents, peers
//! that must not get in (a certificate from another CA, no certificate, a
//! certificate for another name), the settings' mapping and errors, and the
//! configurations of `docs/deployment.md` themselves: the router's ACL is
//! loaded and enforced, the agent's `link` section parses, and the openssl
//! commands (where `openssl` is installed) make certificates that work.
//!
//! A throwaway CA and certificates are made at test time (rcgen) in a
//! temporary directory, removed afterwards. Everything listens on
//! `tls/127.0.0.1:0` (or the router's port) and each test uses its own
//! fleet id, as in `tests/link.rs`.
//!
//! The `tls` feature is on by default; built without it
//! (`--no-default-features`), only the test that TLS settings are refused
//! with a way to fix it remains.
//!
//! ```text
//! cargo test -p firmware_agent --test tls -- --nocapture
//! ```

use firmware_agent::link::{LinkError, LinkSettings, TLS_COMPILED, TlsSettings, zenoh_config};

fn tls_settings(dir: &std::path::Path, name: &str) -> TlsSettings {
    TlsSettings {
        root_ca: dir.join("fleet-ca.pem"),
        certificate: dir.join(format!("{name}.pem")),
        private_key: dir.join(format!("{name}-key.pem")),
        mutual: true,
        verify_name_on_connect: true,
    }
}

#[cfg(not(feature = "tls"))]
#[test]
fn without_the_feature_tls_is_refused_with_the_fix() {
    const { assert!(!TLS_COMPILED) };
    let with_settings = LinkSettings {
        tls: Some(tls_settings(std::path::Path::new("/nonexistent"), "agent")),
        ..LinkSettings::default()
    };
    let endpoint = LinkSettings {
        connect: vec!["tls/127.0.0.1:7447".to_owned()],
        ..LinkSettings::default()
    };
    for settings in [with_settings, endpoint] {
        match zenoh_config(&settings) {
            Err(e @ LinkError::TlsNotCompiled { .. }) => {
                let message = e.to_string();
                eprintln!("{message}");
                assert!(message.contains("--features tls"), "{message}");
            }
            other => panic!("expected TlsNotCompiled, got {other:?}"),
        }
    }
}

#[cfg(feature = "tls")]
mod with_tls {
    use std::path::{Path, PathBuf};
    use std::process::Command;
    use std::thread;
    use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

    use firmware_agent::link::{Inbound, Link, LinkMode, Source};
    use proto::keys::{AgentTopic, Key};
    use proto::{AgentId, FleetId};
    use rcgen::{
        BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer,
        KeyPair, KeyUsagePurpose,
    };
    use zenoh::Wait;

    use super::*;

    const A: AgentId = 3;
    const B: AgentId = 4;

    /// A temporary directory, removed on drop.
    struct Dir(PathBuf);

    impl Dir {
        fn new(tag: &str) -> Dir {
            let nanos = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos());
            let path = std::env::temp_dir()
                .join(format!("magec-tls-{tag}-{}-{nanos}", std::process::id()));
            std::fs::create_dir_all(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            Dir(path)
        }

        fn path(&self) -> &Path {
            &self.0
        }

        /// Writes `text` to `name`; private files get mode 0600.
        fn write(&self, name: &str, text: &str, private: bool) -> PathBuf {
            let path = self.0.join(name);
            std::fs::write(&path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            #[cfg(unix)]
            if private {
                use std::os::unix::fs::PermissionsExt;
                std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            }
            #[cfg(not(unix))]
            let _ = private;
            path
        }
    }

    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// A certificate authority and the certificates it issued, as PEM files
    /// in one directory: `fleet-ca.pem`, then `NAME.pem` and `NAME-key.pem`
    /// for each [`Pki::issue`].
    struct Pki {
        dir: Dir,
        issuer: Issuer<'static, KeyPair>,
    }

    impl Pki {
        fn new(tag: &str, ca_name: &str) -> Pki {
            let mut params = CertificateParams::new(Vec::<String>::new())
                .unwrap_or_else(|e| panic!("CA params: {e}"));
            params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
            params.distinguished_name.push(DnType::CommonName, ca_name);
            params.key_usages = vec![
                KeyUsagePurpose::KeyCertSign,
                KeyUsagePurpose::CrlSign,
                KeyUsagePurpose::DigitalSignature,
            ];
            let key = KeyPair::generate().unwrap_or_else(|e| panic!("CA key: {e}"));
            let cert = params
                .self_signed(&key)
                .unwrap_or_else(|e| panic!("CA certificate: {e}"));
            let dir = Dir::new(tag);
            dir.write("fleet-ca.pem", &cert.pem(), false);
            Pki {
                dir,
                issuer: Issuer::new(params, key),
            }
        }

        /// Issues `NAME.pem` (common name `cn`, subject alternative names
        /// `sans`, server and client use) and `NAME-key.pem`.
        fn issue(&self, name: &str, cn: &str, sans: &[&str]) -> TlsSettings {
            let sans: Vec<String> = sans.iter().map(|s| s.to_string()).collect();
            let mut params =
                CertificateParams::new(sans).unwrap_or_else(|e| panic!("{name} params: {e}"));
            params.distinguished_name.push(DnType::CommonName, cn);
            params.is_ca = IsCa::ExplicitNoCa;
            params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
            params.extended_key_usages = vec![
                ExtendedKeyUsagePurpose::ServerAuth,
                ExtendedKeyUsagePurpose::ClientAuth,
            ];
            params.use_authority_key_identifier_extension = true;
            let key = KeyPair::generate().unwrap_or_else(|e| panic!("{name} key: {e}"));
            let cert = params
                .signed_by(&key, &self.issuer)
                .unwrap_or_else(|e| panic!("{name} certificate: {e}"));
            self.dir.write(&format!("{name}.pem"), &cert.pem(), false);
            self.dir
                .write(&format!("{name}-key.pem"), &key.serialize_pem(), true);
            tls_settings(self.dir.path(), name)
        }

        /// An agent's certificate for loopback: 127.0.0.1 and localhost.
        fn agent(&self, name: &str) -> TlsSettings {
            self.issue(name, name, &["127.0.0.1", "localhost"])
        }
    }

    fn listening(tls: &TlsSettings) -> LinkSettings {
        LinkSettings {
            listen: vec!["tls/127.0.0.1:0".to_owned()],
            tls: Some(tls.clone()),
            ..LinkSettings::default()
        }
    }

    fn connecting(tls: &TlsSettings, to: &[String]) -> LinkSettings {
        LinkSettings {
            connect: to.to_vec(),
            ..listening(tls)
        }
    }

    fn open(settings: &LinkSettings, fleet: FleetId, me: AgentId) -> Link {
        match Link::open(settings, fleet, me, thread::current(), 256) {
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

    /// Waits (parked) for an inbound frame that `want` accepts, skipping
    /// the others; `None` at the deadline.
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

    /// Publishes a frame from `from` and waits for it at `to`.
    fn delivered(from: &Link, to: &Link, fleet: FleetId, id: AgentId, within: Duration) -> bool {
        let frame = [0x5a; 32];
        if let Err(e) = from.publish(&intent(fleet, id), &frame) {
            panic!("{e}");
        }
        recv_until(to, within, |i| {
            matches!(i.source, Source::Peer { from, .. } if from == id) && i.frame() == frame
        })
        .is_some()
    }

    /// What a peer that should have been kept out saw: any frame or peer
    /// event in `within`, while `sender` publishes every 100 ms.
    fn leaks(
        sender: &Link,
        fleet: FleetId,
        id: AgentId,
        outsider: &Link,
        within: Duration,
    ) -> Vec<Source> {
        let deadline = Instant::now() + within;
        let mut seen = Vec::new();
        while Instant::now() < deadline {
            if let Err(e) = sender.publish(&intent(fleet, id), &[1; 8]) {
                panic!("{e}");
            }
            while let Some(i) = recv_until(outsider, Duration::from_millis(100), |_| true) {
                seen.push(i.source);
            }
        }
        seen
    }

    fn open_error(settings: &LinkSettings) -> LinkError {
        match zenoh_config(settings) {
            Err(e) => e,
            Ok(_) => panic!("accepted: {settings:?}"),
        }
    }

    #[test]
    fn mutual_tls_carries_frames_between_two_agents() {
        let fleet = 201;
        let pki = Pki::new("mtls", "test fleet CA");
        let a_tls = pki.agent("agent-a");
        let b_tls = pki.agent("agent-b");
        let start = Instant::now();
        let a = open(&listening(&a_tls), fleet, A);
        let locators = a.locators();
        assert!(
            !locators.is_empty() && locators.iter().all(|l| l.starts_with("tls/127.0.0.1:")),
            "{locators:?}"
        );
        let b = open(&connecting(&b_tls, &locators), fleet, B);
        let up = wait_peer_up(&b, A, Duration::from_secs(5));
        wait_peer_up(&a, B, Duration::from_secs(5));
        assert!(
            delivered(&a, &b, fleet, A, Duration::from_secs(2)),
            "A -> B"
        );
        assert!(
            delivered(&b, &a, fleet, B, Duration::from_secs(2)),
            "B -> A"
        );
        eprintln!(
            "mTLS on {locators:?}: B saw PeerUp({A}) {up:?} after opening; \
             both directions delivered {:?} after A opened",
            start.elapsed()
        );
    }

    #[test]
    fn a_certificate_from_another_ca_gets_no_session() {
        let fleet = 202;
        let pki = Pki::new("foreign", "test fleet CA");
        let rogue_pki = Pki::new("foreign-rogue", "test fleet CA");
        let a = open(&listening(&pki.agent("agent-a")), fleet, A);
        // Same names and addresses as a real agent, signed by another CA.
        let rogue_tls = rogue_pki.agent("agent-b");

        // The rogue dials the agent: the agent's listener refuses it.
        let rogue = open(&connecting(&rogue_tls, &a.locators()), fleet, B);
        let seen = leaks(&a, fleet, A, &rogue, Duration::from_millis(1500));
        assert!(seen.is_empty(), "the rogue saw {seen:?}");
        assert!(a.try_recv().is_none(), "A heard the rogue");
        assert_eq!((a.direct_peers(), rogue.direct_peers()), (0, 0));

        // A real agent dials the rogue: it refuses the rogue's certificate.
        let rogue_listener = open(&listening(&rogue_tls), fleet, B);
        let c = open(
            &connecting(&pki.agent("agent-c"), &rogue_listener.locators()),
            fleet,
            A + 10,
        );
        let seen = leaks(&rogue_listener, fleet, B, &c, Duration::from_millis(1500));
        assert!(
            seen.is_empty(),
            "the real agent accepted the rogue: {seen:?}"
        );
        assert_eq!(c.direct_peers(), 0);
    }

    #[test]
    fn without_a_client_certificate_mutual_tls_refuses_the_peer() {
        let fleet = 203;
        let pki = Pki::new("nocert", "test fleet CA");
        let a = open(&listening(&pki.agent("agent-a")), fleet, A);
        // Trusts the fleet CA (so the server checks out) but, with mTLS off
        // on its side, presents no certificate.
        let anonymous = LinkSettings {
            listen: Vec::new(),
            connect: a.locators(),
            tls: Some(TlsSettings {
                mutual: false,
                ..pki.agent("anonymous")
            }),
            ..LinkSettings::default()
        };
        let config = zenoh_config(&anonymous).unwrap_or_else(|e| panic!("{e}"));
        let raw = zenoh::open(config).wait().unwrap_or_else(|e| panic!("{e}"));
        let heard = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let counter = std::sync::Arc::clone(&heard);
        let _sub = raw
            .declare_subscriber(format!("magec/{fleet}/**"))
            .callback(move |_| {
                counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            })
            .wait()
            .unwrap_or_else(|e| panic!("{e}"));
        let _token = raw
            .liveliness()
            .declare_token(format!("magec/{fleet}/alive/9"))
            .wait()
            .unwrap_or_else(|e| panic!("{e}"));
        let deadline = Instant::now() + Duration::from_millis(1500);
        while Instant::now() < deadline {
            if let Err(e) = a.publish(&intent(fleet, A), &[2; 8]) {
                panic!("{e}");
            }
            thread::sleep(Duration::from_millis(100));
        }
        assert_eq!(heard.load(std::sync::atomic::Ordering::Relaxed), 0);
        assert!(a.try_recv().is_none(), "A heard the anonymous peer");
        assert_eq!(a.direct_peers(), 0);
        let _ = raw.close().wait();
    }

    #[test]
    fn a_certificate_for_another_name_is_refused_on_connect() {
        let fleet = 204;
        let pki = Pki::new("name", "test fleet CA");
        // Signed by the fleet CA, but for another host than the one dialled.
        let elsewhere = pki.issue("agent-a", "agent-a", &["robot-7.fleet.invalid"]);
        let a = open(&listening(&elsewhere), fleet, A);
        let b_tls = pki.agent("agent-b");
        let b = open(&connecting(&b_tls, &a.locators()), fleet, B);
        let seen = leaks(&a, fleet, A, &b, Duration::from_millis(1500));
        assert!(
            seen.is_empty(),
            "B accepted a certificate for another name: {seen:?}"
        );

        // The same certificate passes with the name check off.
        let lax = open(
            &connecting(
                &TlsSettings {
                    verify_name_on_connect: false,
                    ..b_tls
                },
                &a.locators(),
            ),
            fleet,
            B + 10,
        );
        wait_peer_up(&lax, A, Duration::from_secs(5));
    }

    #[test]
    fn settings_map_onto_zenoh_and_errors_name_the_setting() {
        const { assert!(TLS_COMPILED) };
        let pki = Pki::new("settings", "test fleet CA");
        let tls = pki.agent("agent-a");
        let settings = LinkSettings {
            listen: vec!["tls/127.0.0.1:0".into(), "tcp/127.0.0.1:7450".into()],
            connect: vec!["tls/127.0.0.1:7447".into()],
            ..listening(&tls)
        };
        let c = zenoh_config(&settings).unwrap_or_else(|e| panic!("{e}"));
        let get = |key: &str| c.get_json(key).unwrap_or_else(|e| panic!("{key}: {e}"));
        let quoted = |p: &Path| format!("{:?}", p.display().to_string());
        assert_eq!(
            get("transport/link/tls/root_ca_certificate"),
            quoted(&tls.root_ca)
        );
        for side in ["listen", "connect"] {
            assert_eq!(
                get(&format!("transport/link/tls/{side}_certificate")),
                quoted(&tls.certificate)
            );
            assert_eq!(
                get(&format!("transport/link/tls/{side}_private_key")),
                quoted(&tls.private_key)
            );
        }
        assert_eq!(get("transport/link/tls/enable_mtls"), "true");
        assert_eq!(get("transport/link/tls/verify_name_on_connect"), "true");
        assert_eq!(get("transport/link/protocols"), r#"["tls","tcp"]"#);
        let off = LinkSettings {
            tls: Some(TlsSettings {
                mutual: false,
                verify_name_on_connect: false,
                ..tls.clone()
            }),
            ..listening(&tls)
        };
        let c = zenoh_config(&off).unwrap_or_else(|e| panic!("{e}"));
        let get = |key: &str| c.get_json(key).unwrap_or_else(|e| panic!("{key}: {e}"));
        assert_eq!(get("transport/link/tls/enable_mtls"), "false");
        assert_eq!(get("transport/link/tls/verify_name_on_connect"), "false");
        assert_eq!(get("transport/link/protocols"), r#"["tls"]"#);
        // Without TLS nothing changes.
        let plain = zenoh_config(&LinkSettings::default()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            plain.get_json("transport/link/protocols").ok(),
            Some("null".to_owned())
        );

        // A client of a router: connects, listens on nothing.
        let client = LinkSettings {
            listen: Vec::new(),
            connect: vec!["tls/127.0.0.1:7447".into()],
            mode: LinkMode::Client,
            ..listening(&tls)
        };
        let c = zenoh_config(&client).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.get_json("mode").ok().as_deref(), Some(r#""client""#));
        let listening_client = LinkSettings {
            listen: vec!["tls/127.0.0.1:0".into()],
            ..client.clone()
        };
        assert!(matches!(
            open_error(&listening_client),
            LinkError::Config { setting, .. } if setting == "listen"
        ));
        let lost_client = LinkSettings {
            connect: Vec::new(),
            listen: vec!["tls/127.0.0.1:0".into()],
            ..client.clone()
        };
        assert!(matches!(open_error(&lost_client), LinkError::Config { .. }));
        let parsed: LinkSettings = serde_json::from_str(
            r#"{"mode":"client","listen":[],"connect":["tcp/127.0.0.1:7447"],"lease_ms":1000}"#,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(parsed.mode, LinkMode::Client);
        assert!(
            serde_json::from_str::<LinkSettings>(
                r#"{"mode":"router","listen":[],"connect":[],"lease_ms":1000}"#
            )
            .is_err()
        );

        // A tls/ endpoint without settings.
        let bare = LinkSettings {
            connect: vec!["tls/127.0.0.1:7447".into()],
            ..LinkSettings::default()
        };
        match open_error(&bare) {
            LinkError::Config { setting, problem } => {
                assert!(setting.contains("connect/endpoints[0]"), "{setting}");
                assert!(problem.contains("\"tls\""), "{problem}");
            }
            e => panic!("{e:?}"),
        }
        // Settings, but every endpoint plaintext.
        let forgot = LinkSettings {
            tls: Some(tls.clone()),
            ..LinkSettings::default()
        };
        assert!(matches!(
            open_error(&forgot),
            LinkError::Config { setting, problem } if setting == "tls" && problem.contains("tls/HOST:PORT")
        ));
        // A plaintext endpoint off loopback next to TLS.
        for text in [
            "tcp/10.42.0.10:7448",
            "udp/[::]:7448",
            "tcp/robot-3.fleet.lan:7448",
        ] {
            let open = LinkSettings {
                listen: vec!["tls/127.0.0.1:0".into(), text.into()],
                ..listening(&tls)
            };
            match open_error(&open) {
                LinkError::Config { setting, .. } => assert!(setting.contains(text), "{setting}"),
                e => panic!("{text}: {e:?}"),
            }
        }
        for text in ["tcp/[::1]:7448", "udp/localhost:7448", "tcp/127.0.0.2:7448"] {
            let local = LinkSettings {
                listen: vec!["tls/127.0.0.1:0".into(), text.into()],
                ..listening(&tls)
            };
            assert!(zenoh_config(&local).is_ok(), "{text}");
        }

        // Files: missing, not PEM, or the key given as the certificate.
        // Errors name the setting and the path and never quote the file.
        let missing = pki.dir.path().join("nope.pem");
        let junk = pki.dir.write("junk.pem", "not a certificate\n", false);
        let locked = pki.dir.write(
            "locked-key.pem",
            "-----BEGIN ENCRYPTED PRIVATE KEY-----\nMIIB\n-----END ENCRYPTED PRIVATE KEY-----\n",
            true,
        );
        let cases = [
            (
                "tls.root_ca",
                TlsSettings {
                    root_ca: missing.clone(),
                    ..tls.clone()
                },
                missing.clone(),
            ),
            (
                "tls.certificate",
                TlsSettings {
                    certificate: tls.private_key.clone(),
                    ..tls.clone()
                },
                tls.private_key.clone(),
            ),
            (
                "tls.private_key",
                TlsSettings {
                    private_key: junk.clone(),
                    ..tls.clone()
                },
                junk.clone(),
            ),
            (
                "tls.private_key",
                TlsSettings {
                    private_key: tls.certificate.clone(),
                    ..tls.clone()
                },
                tls.certificate.clone(),
            ),
            (
                "tls.private_key",
                TlsSettings {
                    private_key: locked.clone(),
                    ..tls.clone()
                },
                locked.clone(),
            ),
        ];
        let key_text = std::fs::read_to_string(&tls.private_key).unwrap_or_else(|e| panic!("{e}"));
        let key_body = key_text.lines().nth(1).unwrap_or_default().to_owned();
        assert!(key_body.len() > 20);
        for (name, bad, path) in cases {
            let e = open_error(&LinkSettings {
                tls: Some(bad),
                ..listening(&tls)
            });
            let message = e.to_string();
            eprintln!("{message}");
            assert!(!message.contains(&key_body), "key material in {message}");
            match e {
                LinkError::TlsFile {
                    setting, path: p, ..
                } => {
                    assert_eq!((setting, &p), (name, &path));
                    assert!(message.contains(&path.display().to_string()), "{message}");
                }
                e => panic!("{name}: {e:?}"),
            }
        }

        // The JSON form: mutual and name checks default on, unknown fields
        // refused, and configurations without `tls` unchanged.
        let text = format!(
            r#"{{"listen":["tls/127.0.0.1:0"],"connect":[],"lease_ms":1000,
                "tls":{{"root_ca":{:?},"certificate":{:?},"private_key":{:?}}}}}"#,
            tls.root_ca, tls.certificate, tls.private_key
        );
        let parsed: LinkSettings = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(parsed, listening(&tls));
        let back: LinkSettings =
            serde_json::from_str(&serde_json::to_string(&parsed).unwrap_or_default())
                .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back, parsed);
        let typo = text.replace("\"private_key\"", "\"key\"");
        assert!(serde_json::from_str::<LinkSettings>(&typo).is_err());
        let old: LinkSettings = serde_json::from_str(
            r#"{"listen":["tcp/127.0.0.1:7448"],"connect":[],"lease_ms":1000}"#,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(old.tls, None);
        assert_eq!(old.mode, LinkMode::Peer);
        let shown = serde_json::to_string(&LinkSettings::default()).unwrap_or_default();
        assert!(!shown.contains("tls") && !shown.contains("mode"), "{shown}");
    }

    /// The configurations of `docs/deployment.md` (router, agent, openssl).
    mod deployment;
}
