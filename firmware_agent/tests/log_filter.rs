//! `MAGEC_LOG`, the agent's log filter: a directive it cannot read stops the
//! agent before anything starts, with an error that names the variable and
//! what it expects, instead of being replaced by the default unsaid.

use std::process::Command;

fn agent_with_log(filter: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_firmware-agent"))
        .args(["--print-config", "--map", "cumberland"])
        .env("MAGEC_LOG", filter)
        .output()
        .expect("the agent binary runs")
}

#[test]
fn an_unreadable_log_filter_is_refused_naming_it() {
    for bad in ["zenoh=loud", "a=b=c"] {
        let out = agent_with_log(bad);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {stderr}");
        assert!(
            stderr.contains(&format!("MAGEC_LOG={bad:?}")) && stderr.contains("target=level"),
            "{bad}: {stderr}"
        );
    }
}

#[test]
fn a_readable_log_filter_lets_the_agent_go_on() {
    // The configuration is incomplete on purpose: the agent gets past its
    // logging and stops at the configuration, which it names.
    let out = agent_with_log("info,zenoh=warn,firmware_agent::link=debug");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("MAGEC_LOG"), "{stderr}");
    assert!(stderr.contains("config"), "{stderr}");
}
