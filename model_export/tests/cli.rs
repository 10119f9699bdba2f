//! `model-export` as a user meets it: evaluating the shipped policy, and
//! clear one-line errors for bad input.

use std::process::Command;

fn model_export(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_model-export"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_shipped_policy_evaluates_with_hil_sim_flags() {
    let (code, stdout, stderr) = model_export(&[
        "eval",
        "--checkpoint",
        "models/magec-lean.safetensors",
        "--attrition",
        "none",
        "--duration",
        "900",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("one JSON object");
    assert_eq!(v["strategy"], "magec");
    assert_eq!(v["scenario"]["strategy"], "magec");
    let avg = v["avg_idleness_s"].as_f64().unwrap();
    // Zero-shot on Cumberland, 6 robots: far below a random walk (≈ 200 s)
    // and above the 27.3 s bound no strategy can beat.
    assert!((27.3..100.0).contains(&avg), "{avg}");
    assert!(
        v["messages_sent"].as_u64().unwrap() > 0,
        "MAGEC agents share intents"
    );
}

#[test]
fn bad_input_gives_one_clear_line() {
    for (args, needle) in [
        (
            vec!["eval", "--checkpoint", "/nonexistent.safetensors"],
            "No such file",
        ),
        (vec!["eval", "--checkpoint", "Cargo.toml"], "checkpoint"),
        (vec!["eval", "--map", "atlantis"], "unknown map"),
        (
            vec!["train", "--config", "/nonexistent.toml", "--out", "/tmp/x"],
            "cannot read",
        ),
        (
            vec!["train", "--config", "README.md", "--out", "/tmp/x"],
            "README.md",
        ),
        (vec!["eval", "--bogus"], "--bogus"),
    ] {
        let (code, _, stderr) = model_export(&args);
        assert_ne!(code, 0, "{args:?}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}
