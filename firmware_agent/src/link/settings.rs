//! How an agent reaches its fleet ([`LinkSettings`], with TLS) and the one
//! translation of it into Zenoh's configuration ([`zenoh_config`]), which
//! checks every endpoint and file and says which setting is wrong. It opens
//! no session: [`super::Link::open`] does.

use std::path::{Path, PathBuf};

/// Shortest lease accepted: below this, scheduler jitter on a loaded machine
/// (four keep-alives per lease) would declare healthy peers lost.
pub const MIN_LEASE_MS: u64 = 100;

/// How to reach the fleet.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkSettings {
    /// Zenoh endpoints to listen on, e.g. "tcp/127.0.0.1:7447".
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to.
    pub connect: Vec<String>,
    /// Liveliness lease (transport/link/tx/lease), milliseconds: a frozen
    /// peer is declared lost after about this long.
    pub lease_ms: u64,
    /// TLS for `tls/` endpoints (needs the `tls` feature). Absent (the
    /// default): plaintext `tcp`/`udp` only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tls: Option<TlsSettings>,
    /// `peer` (the default) or `client` of a Zenoh router.
    #[serde(default, skip_serializing_if = "LinkMode::is_peer")]
    pub mode: LinkMode,
}

/// How the agent's Zenoh session takes part in the fleet's network.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkMode {
    /// A Zenoh peer: listens and connects as configured, and meshes with
    /// the peers that gossip finds.
    #[default]
    Peer,
    /// A Zenoh client of a router, the first reachable `connect` endpoint:
    /// every message goes through the router, where an access-control list
    /// applies (`docs/deployment.md`). A Zenoh 1.10 router does not forward
    /// between peers, so this is the mode for a fleet behind a router. A
    /// client listens on nothing (`listen` must be empty). Unlike a peer,
    /// [`Link::open`] fails when no router is reachable (Zenoh's default
    /// for clients; the robot's supervisor restarts the agent); once
    /// connected, a lost router is reconnected to in the background.
    Client,
}

impl LinkMode {
    fn is_peer(&self) -> bool {
        *self == LinkMode::Peer
    }

    fn as_str(self) -> &'static str {
        match self {
            LinkMode::Peer => "peer",
            LinkMode::Client => "client",
        }
    }
}

/// Whether this build has Zenoh's TLS transport (the `tls` feature).
pub const TLS_COMPILED: bool = cfg!(feature = "tls");

/// TLS for the fleet link: `link.tls` in the agent's configuration, e.g.
///
/// ```json
/// { "root_ca": "/etc/magec/tls/fleet-ca.pem",
///   "certificate": "/etc/magec/tls/agent.pem",
///   "private_key": "/etc/magec/tls/agent-key.pem" }
/// ```
///
/// One certificate serves both directions: Zenoh's `listen_*` (what this
/// agent shows peers that connect to it) and `connect_*` (what it shows the
/// peers it connects to) keys are both set from it, so it needs the
/// `serverAuth` and `clientAuth` extended key usages and, for
/// [`verify_name_on_connect`](Self::verify_name_on_connect), the robot's
/// host names or IP addresses as subject alternative names.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsSettings {
    /// PEM certificate of the fleet's certificate authority
    /// (`transport/link/tls/root_ca_certificate`). Peers' certificates must
    /// chain to it. (Zenoh also trusts the public Web PKI roots for servers
    /// it connects to: keep `verify_name_on_connect` on, with names no
    /// public CA would certify, such as private IP addresses.)
    pub root_ca: PathBuf,
    /// This agent's PEM certificate chain, leaf first
    /// (`listen_certificate` and `connect_certificate`).
    pub certificate: PathBuf,
    /// The certificate's PEM private key, PKCS#8, RSA or SEC1 EC
    /// (`listen_private_key` and `connect_private_key`). Only its path is
    /// ever handled here; keep the file mode 0600.
    pub private_key: PathBuf,
    /// Mutual TLS (`enable_mtls`, default on): listeners demand a
    /// certificate signed by `root_ca` from every peer, and this agent
    /// presents its own when connecting. Off, anyone who can reach a
    /// listener gets an (encrypted) session with the fleet.
    #[serde(default = "yes")]
    pub mutual: bool,
    /// When connecting, the peer's certificate must name the endpoint's host
    /// (`verify_name_on_connect`, default on).
    #[serde(default = "yes")]
    pub verify_name_on_connect: bool,
}

fn yes() -> bool {
    true
}

impl Default for LinkSettings {
    /// Loopback on a port the system picks, connecting nowhere: the first
    /// agent of a local fleet. Never all interfaces.
    fn default() -> Self {
        LinkSettings {
            listen: vec!["tcp/127.0.0.1:0".to_owned()],
            connect: Vec::new(),
            lease_ms: 1000,
            tls: None,
            mode: LinkMode::Peer,
        }
    }
}

/// Why the link could not be set up or could not send.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A setting is unusable; `setting` names it (and the endpoint, if one).
    #[error("link setting {setting}: {problem}")]
    Config { setting: String, problem: String },
    /// Zenoh refused an operation.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// [`Link::publish`] on a key this agent does not own.
    #[error("not one of this agent's keys: {0}")]
    NotOwnKey(String),
    /// A frame longer than any peer accepts ([`proto::MAX_ENCODED_LEN`]).
    #[error("frame of {len} bytes is longer than the {max} bytes peers accept")]
    Oversized { len: usize, max: usize },
    /// A TLS certificate or key file that cannot be used; `setting` names
    /// the field (`tls.root_ca`, `tls.certificate` or `tls.private_key`).
    /// Never quotes the file's contents.
    #[error("link setting {setting} ({}): {problem}", path.display())]
    TlsFile {
        setting: &'static str,
        path: PathBuf,
        problem: String,
    },
    /// TLS was asked for (`setting`: the `tls` settings or a `tls/`
    /// endpoint) by a build without Zenoh's TLS transport.
    #[error(
        "link setting {setting}: this build has no TLS transport; build with the `tls` \
         feature, a default one that `--no-default-features` turns off \
         (`cargo build --release -p firmware_agent --features tls`, or \
         `--features firmware_agent/tls` from a crate that depends on it)"
    )]
    TlsNotCompiled { setting: String },
}

pub(super) fn config_error(setting: impl Into<String>, problem: impl Into<String>) -> LinkError {
    LinkError::Config {
        setting: setting.into(),
        problem: problem.into(),
    }
}

/// Builds the Zenoh configuration: peer mode (or client, see
/// [`LinkMode`]), multicast scouting off,
/// `scouting/delay` 0 (open returns at once; connections complete in the
/// background and show up as [`Source::PeerUp`]), the listen and connect
/// endpoints exactly as given (never the default all-interfaces listener),
/// `transport/link/tx/lease` = `lease_ms` with 4 keep-alives per lease, and
/// timestamping on for peers, so every sample carries the sender's HLC
/// timestamp ([`Inbound::sent_unix_ns`]) to measure latency with.
///
/// With [`LinkSettings::tls`], also `transport/link/tls/*` (paths only) and
/// `transport/link/protocols` = the protocols of the endpoints, `tls` and
/// any loopback-only plaintext ones.
///
/// Only `tcp`, `udp` and (with the `tls` feature) `tls` transports are
/// compiled in; any other protocol, an endpoint that does not parse, a
/// lease under [`MIN_LEASE_MS`] or having neither listen nor connect
/// endpoints (for a client: listen endpoints, or no connect endpoint) is
/// an error naming the setting. So are a `tls/` endpoint
/// without `tls` settings, `tls` settings with no `tls/` endpoint (the link
/// would be plaintext), a plaintext endpoint on a non-loopback address next
/// to `tls`, and a certificate or key file that is missing, unreadable or
/// not PEM ([`LinkError::TlsFile`], naming the setting and the path). TLS
/// in a build without the `tls` feature is [`LinkError::TlsNotCompiled`].
pub fn zenoh_config(s: &LinkSettings) -> Result<zenoh::Config, LinkError> {
    if s.tls.is_some() && !TLS_COMPILED {
        return Err(LinkError::TlsNotCompiled {
            setting: "tls".to_owned(),
        });
    }
    let mut protocols: Vec<String> = Vec::new();
    for (family, endpoints) in [("listen", &s.listen), ("connect", &s.connect)] {
        for (i, text) in endpoints.iter().enumerate() {
            let setting = format!("{family}/endpoints[{i}] ({text:?})");
            let endpoint: zenoh::config::EndPoint = text
                .parse()
                .map_err(|e| config_error(&setting, format!("not a Zenoh endpoint: {e}")))?;
            let protocol = endpoint.protocol();
            let protocol = protocol.as_str();
            match protocol {
                "tcp" | "udp" => {
                    if s.tls.is_some() && !is_loopback(endpoint.address().as_str()) {
                        return Err(config_error(
                            setting,
                            "a plaintext endpoint while `tls` is set: anyone on that network \
                             could read and inject fleet traffic; write it as tls/HOST:PORT \
                             (plaintext is allowed on loopback addresses only)",
                        ));
                    }
                }
                "tls" if !TLS_COMPILED => return Err(LinkError::TlsNotCompiled { setting }),
                "tls" if s.tls.is_none() => {
                    return Err(config_error(
                        setting,
                        "a tls/ endpoint needs the `tls` settings: \
                         \"tls\": { \"root_ca\": PEM file, \"certificate\": PEM file, \
                         \"private_key\": PEM file } (docs/deployment.md)",
                    ));
                }
                "tls" => {}
                other => {
                    let compiled = if TLS_COMPILED {
                        "tcp, udp and tls"
                    } else {
                        "tcp and udp"
                    };
                    return Err(config_error(
                        setting,
                        format!("protocol {other:?} is not compiled in (only {compiled})"),
                    ));
                }
            }
            if !protocols.iter().any(|p| p == protocol) {
                protocols.push(protocol.to_owned());
            }
        }
    }
    if s.listen.is_empty() && s.connect.is_empty() {
        return Err(config_error(
            "listen/connect",
            "both empty: this agent could reach no one and no one could reach it",
        ));
    }
    if s.mode == LinkMode::Client {
        if !s.listen.is_empty() {
            return Err(config_error(
                "listen",
                "a client listens on nothing: leave `listen` empty (what would connect \
                 to this agent connects to the router instead)",
            ));
        }
        if s.connect.is_empty() {
            return Err(config_error(
                "connect",
                "a client needs the router's endpoint to connect to",
            ));
        }
    }
    if s.lease_ms < MIN_LEASE_MS {
        return Err(config_error(
            "lease_ms",
            format!(
                "{} ms is below the minimum of {MIN_LEASE_MS} ms",
                s.lease_ms
            ),
        ));
    }
    let tls = match &s.tls {
        Some(tls) => {
            if !protocols.iter().any(|p| p == "tls") {
                return Err(config_error(
                    "tls",
                    "set, but no listen or connect endpoint is tls/: the link would be \
                     plaintext; write the endpoints as tls/HOST:PORT",
                ));
            }
            Some(tls_entries(tls, &protocols)?)
        }
        None => None,
    };

    let to_json = |v: &Vec<String>| {
        serde_json::to_string(v).map_err(|e| config_error("endpoints", e.to_string()))
    };
    let listen = to_json(&s.listen)?;
    let connect = to_json(&s.connect)?;
    let lease = s.lease_ms.to_string();
    let mode = format!("{:?}", s.mode.as_str());

    let mut c = zenoh::Config::default();
    for (key, value) in [
        ("mode", mode.as_str()),
        ("listen/endpoints", listen.as_str()),
        ("connect/endpoints", connect.as_str()),
        ("scouting/multicast/enabled", "false"),
        ("scouting/delay", "0"),
        ("transport/link/tx/lease", lease.as_str()),
        ("transport/link/tx/keep_alive", "4"),
        ("timestamping/enabled", "true"),
    ] {
        c.insert_json5(key, value)
            .map_err(|e| config_error(key, format!("{value}: {e}")))?;
    }
    for (key, value) in tls.iter().flatten() {
        // Values are paths, booleans and protocol names: safe to show.
        c.insert_json5(key, value)
            .map_err(|e| config_error(*key, format!("{value}: {e}")))?;
    }
    Ok(c)
}

/// Whether an endpoint address (`HOST:PORT`, `[V6]:PORT`) is a loopback
/// address or `localhost`.
fn is_loopback(address: &str) -> bool {
    let host = address.rsplit_once(':').map_or(address, |(host, _)| host);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host.eq_ignore_ascii_case("localhost")
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// The `transport/link/tls/*` and `transport/link/protocols` entries, after
/// checking that every file is there, readable and PEM of the right kind.
fn tls_entries(
    tls: &TlsSettings,
    protocols: &[String],
) -> Result<Vec<(&'static str, String)>, LinkError> {
    let ca = pem_path("tls.root_ca", &tls.root_ca, Pem::Certificate)?;
    let certificate = pem_path("tls.certificate", &tls.certificate, Pem::Certificate)?;
    let key = pem_path("tls.private_key", &tls.private_key, Pem::PrivateKey)?;
    let json = |v: &str| serde_json::Value::from(v).to_string();
    let protocols = serde_json::Value::from(protocols.to_vec()).to_string();
    Ok(vec![
        ("transport/link/tls/root_ca_certificate", json(ca)),
        ("transport/link/tls/listen_certificate", json(certificate)),
        ("transport/link/tls/listen_private_key", json(key)),
        ("transport/link/tls/connect_certificate", json(certificate)),
        ("transport/link/tls/connect_private_key", json(key)),
        ("transport/link/tls/enable_mtls", tls.mutual.to_string()),
        (
            "transport/link/tls/verify_name_on_connect",
            tls.verify_name_on_connect.to_string(),
        ),
        ("transport/link/protocols", protocols),
    ])
}

#[derive(Clone, Copy)]
enum Pem {
    Certificate,
    PrivateKey,
}

fn tls_file_error(setting: &'static str, path: &Path, problem: impl Into<String>) -> LinkError {
    LinkError::TlsFile {
        setting,
        path: path.to_owned(),
        problem: problem.into(),
    }
}

/// Checks that `path` is a readable PEM file of the `kind` wanted and
/// returns it as the string Zenoh takes. Nothing read from the file goes
/// into an error or a log line.
fn pem_path<'a>(setting: &'static str, path: &'a Path, kind: Pem) -> Result<&'a str, LinkError> {
    let text = path.to_str().ok_or_else(|| {
        tls_file_error(
            setting,
            path,
            "not valid UTF-8 (Zenoh takes paths as strings)",
        )
    })?;
    let bytes = std::fs::read(path)
        .map_err(|e| tls_file_error(setting, path, format!("cannot read it: {e}")))?;
    let has = |marker: &[u8]| bytes.windows(marker.len()).any(|w| w == marker);
    let (found, wanted) = match kind {
        Pem::Certificate => (
            has(b"-----BEGIN CERTIFICATE-----"),
            "a PEM certificate (a `-----BEGIN CERTIFICATE-----` block)",
        ),
        Pem::PrivateKey => (
            has(b"-----BEGIN ") && has(b"PRIVATE KEY-----"),
            "a PEM private key (a `-----BEGIN PRIVATE KEY-----`, `RSA PRIVATE KEY` or \
             `EC PRIVATE KEY` block)",
        ),
    };
    let encrypted = matches!(kind, Pem::PrivateKey)
        && (has(b"ENCRYPTED PRIVATE KEY") || has(b"Proc-Type: 4,ENCRYPTED"));
    drop(bytes);
    if encrypted {
        return Err(tls_file_error(
            setting,
            path,
            "the key is encrypted and Zenoh cannot ask for its pass phrase; store it \
             unencrypted, mode 0600 (`openssl pkey -in KEY -out PLAIN`)",
        ));
    }
    if !found {
        return Err(tls_file_error(setting, path, format!("not {wanted}")));
    }
    #[cfg(unix)]
    if matches!(kind, Pem::PrivateKey) {
        use std::os::unix::fs::PermissionsExt;
        if let Ok(meta) = std::fs::metadata(path) {
            let mode = meta.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                tracing::warn!(
                    setting,
                    path = %path.display(),
                    mode = %format!("{mode:o}"),
                    "the TLS private key is readable by other users; chmod 600 it"
                );
            }
        }
    }
    Ok(text)
}
