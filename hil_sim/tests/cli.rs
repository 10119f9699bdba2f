//! The `hil-sim` command line as a user meets it.

use std::process::Command;

fn hil_sim(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_hil-sim"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn json_run_has_every_documented_field() {
    let (code, stdout, _) = hil_sim(&["run", "--duration", "600", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("one JSON object");
    for key in [
        "avg_idleness_s",
        "mean_interval_s",
        "worst_idleness_s",
        "stddev_idleness_s",
        "visits",
        "agents_lost",
        "sim_s",
        "wall_s",
        "messages_sent",
        "messages_delivered",
    ] {
        assert!(
            v.get(key).is_some_and(|x| x.is_number()),
            "missing {key}: {v}"
        );
    }
    assert_eq!(v["sim_s"], 600.0);
    assert_eq!(v["agents_lost"], 1, "one robot lost at 300 s within 600 s");
}

#[test]
fn readable_summary_by_default() {
    let (code, stdout, _) = hil_sim(&["run", "--strategy", "cr", "--duration", "300"]);
    assert_eq!(code, 0);
    assert!(stdout.contains("time-averaged idleness"), "{stdout}");
    assert!(stdout.contains("mean visit interval"), "{stdout}");
}

#[test]
fn out_dir_gets_a_time_series_and_the_summary() {
    let dir = std::env::temp_dir().join(format!("hil-sim-cli-{}", std::process::id()));
    let (code, _, stderr) = hil_sim(&["run", "--duration", "120", "--out", dir.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    for col in ["t_s", "avg_idleness_s", "max_idleness_s", "agents_alive"] {
        assert!(header.split(',').any(|c| c == col), "{header}");
    }
    assert_eq!(lines.count(), 121, "one row per second, 0..=120");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(summary["avg_idleness_s"].is_number());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_gives_one_clear_line_and_a_failure_code() {
    for (args, needle) in [
        (vec!["run", "--map", "atlantis"], "unknown map"),
        (vec!["run", "--strategy", "magic"], "unknown strategy"),
        (vec!["run", "--agents", "x"], "--agents"),
        (vec!["run", "--agents", "0"], "at least 1"),
        (vec!["run", "--burst", "0.5"], "--burst"),
        (vec!["run", "--speed", "0"], "--speed"),
        (vec!["run", "--comms", "1.5"], "--comms"),
        (vec!["run", "--obs-radius", "-3"], "--obs-radius"),
        (vec!["run", "--attrition", "300,soon"], "soon"),
        (vec!["run", "--start", "somewhere"], "--start"),
        (vec!["run", "--duration", "0"], "--duration"),
        (vec!["run", "--map", "/nonexistent/x.graph"], "cannot read"),
        (vec!["run", "--bogus"], "--bogus"),
        (
            vec!["run", "--strategy", "magec", "--model", "/nonexistent.onnx"],
            "/nonexistent.onnx",
        ),
        (
            vec!["run", "--strategy", "magec", "--model", "Cargo.toml"],
            "not an ONNX protobuf",
        ),
    ] {
        let (code, stdout, stderr) = hil_sim(&args);
        assert_ne!(code, 0, "{args:?}");
        assert!(stdout.is_empty(), "{args:?}: {stdout}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[test]
fn a_bad_map_file_names_file_and_line() {
    let path = std::env::temp_dir().join(format!("bad-{}.graph", std::process::id()));
    std::fs::write(
        &path,
        "2\n10\n10\n1\n0\n0\n\n0\n0\n0\n1\n1\nE\n5\n\n1\n5\n0\n2\n0\nW\n5\n7\nW\n5\n",
    )
    .unwrap();
    let (code, _, stderr) = hil_sim(&["run", "--map", path.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(
        stderr.contains(&format!("{}:23:", path.display())),
        "{stderr}"
    );
    assert!(stderr.contains("does not exist"), "{stderr}");
    std::fs::remove_file(&path).ok();
}

#[test]
fn every_strategy_runs_on_every_shipped_map() {
    for map in firmware_agent::map::SHIPPED_MAPS {
        for k in firmware_agent::strategy::StrategyKind::ALL {
            let (code, stdout, stderr) =
                hil_sim(&["run", "--map", map, "--strategy", k.name(), "--json"]);
            assert_eq!(code, 0, "{map} {k}: {stderr}");
            let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
            assert!(
                v["avg_idleness_s"].as_f64().is_some_and(|a| a > 0.0),
                "{map} {k}"
            );
        }
    }
}

#[test]
fn maps_lists_every_shipped_map_with_its_tour() {
    let (code, stdout, _) = hil_sim(&["maps", "--json"]);
    assert_eq!(code, 0);
    let rows: Vec<serde_json::Value> = serde_json::from_str(&stdout).unwrap();
    assert_eq!(
        rows.len(),
        firmware_agent::map::SHIPPED_MAPS.len() + firmware_agent::map::SYNTHETIC_MAPS.len()
    );
    let office = rows.iter().find(|r| r["name"] == "office-120").unwrap();
    assert_eq!(office["nodes"].as_u64(), Some(120));
    let c = rows.iter().find(|r| r["name"] == "cumberland").unwrap();
    assert_eq!(
        (c["nodes"].as_u64(), c["edges"].as_u64()),
        (Some(40), Some(44))
    );
    assert!((c["tour_length_m"].as_f64().unwrap() - 373.3).abs() < 0.1);
}
