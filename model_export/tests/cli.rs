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
        (
            vec![
                "export",
                "--int8",
                "--calibration",
                "/nonexistent.json",
                "--out",
                "/tmp/x.onnx",
            ],
            "/nonexistent.json",
        ),
        (
            vec![
                "export",
                "--int8",
                "--calibration",
                "README.md",
                "--out",
                "/tmp/x.onnx",
            ],
            "not a recording",
        ),
        (
            vec!["export", "--out", "/nonexistent-dir/x.onnx"],
            "/nonexistent-dir",
        ),
    ] {
        let (code, _, stderr) = model_export(&args);
        assert_ne!(code, 0, "{args:?}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}

/// `validate` scores the shipped checkpoint on a config's validation
/// episodes, one row each, and the score is the geometric mean of the rows'
/// ratios. (A small set: one graph, two fleet sizes, two delivery rates,
/// 300 s.)
#[test]
fn validate_prints_one_ratio_per_episode_and_their_geometric_mean() {
    let dir = std::env::temp_dir().join(format!("magec-validate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("small.toml");
    let lean =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/lean.toml")).unwrap();
    let start = lean.find("[validation]").unwrap();
    let small = format!(
        "{}[validation]\ngraphs = 1\nagents = [2, 4]\ncomms = [0.1, 1.0]\nobs_radius_m = 40.0\nduration_s = 300.0\n",
        &lean[..start]
    );
    std::fs::write(&config, small).unwrap();
    let (code, stdout, stderr) = model_export(&["validate", "--config", config.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    let ratios: Vec<f64> = stdout
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| graph"))
        .map(|l| {
            l.trim_end_matches(" |")
                .rsplit("| ")
                .next()
                .unwrap()
                .parse()
                .unwrap()
        })
        .collect();
    assert_eq!(ratios.len(), 4, "{stdout}");
    assert!(ratios.iter().all(|r| r.is_finite() && *r > 0.0), "{stdout}");
    let geometric = |rs: &[f64]| (rs.iter().map(|r| r.ln()).sum::<f64>() / rs.len() as f64).exp();
    // The rows print three decimals: each true ratio is within 5e-4 of its
    // row, so the geometric mean is within these bounds.
    let lo = geometric(&ratios.iter().map(|r| r - 5e-4).collect::<Vec<_>>());
    let hi = geometric(&ratios.iter().map(|r| r + 5e-4).collect::<Vec<_>>());
    let score: f64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("score (geometric mean of the ratios): "))
        .expect("a score line")
        .parse()
        .unwrap();
    // The score prints four decimals.
    assert!(
        (lo - 5e-5..=hi + 5e-5).contains(&score),
        "{score} outside {lo}..{hi}: {stdout}"
    );
    assert!(
        stdout.contains("10% delivered") && stdout.contains("100% delivered"),
        "{stdout}"
    );
    let (code, _, stderr) = model_export(&["validate", "--config", "/nonexistent.toml"]);
    assert_ne!(code, 0);
    assert!(stderr.contains("cannot read"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn record_then_export_int8_from_the_recording() {
    let dir = std::env::temp_dir().join(format!("magec-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (obs, onnx) = (dir.join("obs.json"), dir.join("actor-int8.onnx"));
    let (code, _, stderr) = model_export(&[
        "record",
        "--decisions",
        "50",
        "--out",
        obs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    let (code, _, stderr) = model_export(&[
        "export",
        "--int8",
        "--calibration",
        obs.to_str().unwrap(),
        "--out",
        onnx.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    // The export reports its parity on the recording, map by map.
    assert!(
        stderr.contains("cumberland") && stderr.contains("same greedy action"),
        "{stderr}"
    );
    let map = firmware_agent::map::shipped("cumberland").unwrap();
    let capacity = firmware_agent::policy::Capacity::for_map(&map, 6);
    let model = firmware_agent::policy::Model::load(&onnx, capacity).expect("the runtime loads it");
    assert_eq!(
        model.info().precision,
        firmware_agent::policy::Precision::Int8
    );
    assert!(
        model
            .info()
            .calibration
            .as_deref()
            .unwrap_or("")
            .contains("100 observations")
    );
    std::fs::remove_dir_all(&dir).ok();
}
