//! End to end, through the `hil-sim` command line: the paper suite's quick
//! variant, its report checked against its own `runs.csv`, its plots'
//! labels, a re-run that finds everything done; and a suite with a run that
//! cannot start.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Instant;

use hil_sim::experiment::store::{RunRecord, read_runs_csv, read_series};
use tests::binaries;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("magec-exp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn experiment(args: &[&str]) -> Output {
    Command::new(binaries().join("hil-sim"))
        .arg("experiment")
        .args(args)
        .output()
        .expect("start hil-sim")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The rows of the first table under `heading` within the section `section`
/// of a markdown report, as header → cell maps.
fn table(md: &str, section: &str, heading: &str) -> Vec<BTreeMap<String, String>> {
    let from = md
        .find(section)
        .unwrap_or_else(|| panic!("no {section} in the report"));
    let rest = &md[from..];
    let at = rest
        .find(heading)
        .unwrap_or_else(|| panic!("no {heading} under {section}"));
    let mut lines = rest[at..]
        .lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'));
    let cells = |l: &str| -> Vec<String> {
        l.trim()
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().to_string())
            .collect()
    };
    let header = cells(lines.next().expect("a table header"));
    lines
        .skip(1)
        .map(|l| header.iter().cloned().zip(cells(l)).collect())
        .collect()
}

/// `mean ± sd (n)` from a cell, bold or not: mean, sd and n.
fn cell_value(cell: &str) -> (f64, f64, usize) {
    let c = cell.trim_matches('*');
    let (m, rest) = c
        .split_once(" ± ")
        .unwrap_or_else(|| panic!("cell {cell:?} is not mean ± sd (n)"));
    let (s, n) = rest
        .split_once(" (")
        .unwrap_or_else(|| panic!("cell {cell:?} does not show n"));
    (
        m.parse().unwrap(),
        s.parse().unwrap(),
        n.trim_end_matches(')').parse().unwrap(),
    )
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 {
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (mean, sd)
}

/// The texts an SVG chart draws.
fn svg_texts(path: &Path) -> Vec<String> {
    let svg = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..t.find("</text>")?];
            Some(body.trim().to_string())
        })
        .collect()
}

const PAPER_STRATEGIES: [&str; 10] = [
    "magec", "ahpa", "sebs", "cbls", "gbs", "dtag", "dtap", "hcr", "cyclic", "random",
];

#[test]
fn the_quick_paper_suite_reports_what_its_runs_say() {
    let dir = scratch("paper");
    let out_arg = dir.to_str().unwrap();
    let started = Instant::now();
    let out = experiment(&["--suite", "paper", "--quick", "--out", out_arg]);
    let wall = started.elapsed().as_secs_f64();
    assert!(
        out.status.success(),
        "{}\n{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    eprintln!("paper --quick: {wall:.1} s; {}", text(&out.stdout).trim());

    // 10 strategies × 6 settings + MAGEC at 0, 30, 70 and 100 % (10 and
    // 50 % are comparison runs already): one row and one series per run.
    let records = read_runs_csv(&dir.join("runs.csv")).unwrap();
    assert_eq!(records.len(), 64);
    for r in &records {
        assert_eq!(
            (r.duration_s, r.seed, r.map.as_str()),
            (600.0, 0, "cumberland")
        );
        let series = read_series(&dir.join("timeseries").join(format!("{}.csv", r.key))).unwrap();
        // One sample per second, 0 s to 600 s.
        assert_eq!(series.len(), 601, "{}", r.key);
        assert_eq!(series.last().map(|s| s.t_s), Some(600.0));
        assert!(r.avg_idleness_s > 27.2, "{} beat the lower bound", r.key);
    }

    // The time-averaged table of the comparison, recomputed from runs.csv.
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    // The report names MAGEC's actor by the digest of the shipped file in
    // this checkout (the bytes the binary embeds).
    let shipped = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/magec-lean-int8.onnx"
    ))
    .unwrap();
    let actor = format!(
        "- MAGEC's actor: `magec-lean-int8` (sha256:{})",
        model_export::export::sha256_hex(&shipped)
    );
    assert!(md.lines().any(|l| l == actor), "no line {actor:?}");
    let rows = table(&md, "## comparison", "### Time-averaged idleness (s)");
    assert_eq!(rows.len(), 6);
    for row in &rows {
        for k in PAPER_STRATEGIES {
            let runs: Vec<&RunRecord> = records
                .iter()
                .filter(|r| {
                    r.strategy == k
                        && r.map == row["map"]
                        && r.agents.to_string() == row["robots"]
                        && (if r.obs_radius_m.0.is_finite() {
                            r.obs_radius_m.0.to_string()
                        } else {
                            "∞".into()
                        }) == row["radius (m)"]
                        && (r.comms * 100.0).to_string() == row["comms (%)"]
                        && (if r.attrition_s.is_empty() {
                            "none".to_string()
                        } else {
                            r.attrition_s.replace(';', ", ")
                        }) == row["attrition (s)"]
                })
                .collect();
            assert_eq!(runs.len(), 1, "{k} in {row:?}");
            let (mean, sd) = mean_sd(&runs.iter().map(|r| r.avg_idleness_s).collect::<Vec<_>>());
            let (shown, shown_sd, n) = cell_value(&row[k]);
            assert!(
                (shown - mean).abs() <= 0.05 && (shown_sd - sd).abs() <= 0.05,
                "{k} {row:?}: report {shown} ± {shown_sd}, runs.csv {mean} ± {sd}"
            );
            assert_eq!(n, runs.len(), "{k} {row:?}: n");
        }
        assert_eq!(row["ideal cyclic"], "47.9");
        assert_eq!(row["lower bound"], "27.3");
    }

    // The summary and the plots: axes with units, every strategy in the
    // legend, attrition marked where robots are lost.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"]["runs"], 64);
    assert_eq!(summary["outcome"]["failures"].as_array().unwrap().len(), 0);
    let plots: Vec<PathBuf> = std::fs::read_dir(dir.join("plots"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let svgs: Vec<&PathBuf> = plots
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "svg"))
        .collect();
    assert_eq!(svgs.len(), 8, "6 time series, bars, sweep: {plots:?}");
    for svg in &svgs {
        assert!(svg.with_extension("png").is_file(), "{}", svg.display());
        let name = svg.file_name().unwrap().to_string_lossy().into_owned();
        let texts = svg_texts(svg);
        let has = |t: &str| texts.iter().any(|x| x == t);
        if name.contains("timeseries") {
            assert!(
                has("time (s)") && has("average idleness (s)"),
                "{name}: {texts:?}"
            );
            for k in PAPER_STRATEGIES {
                assert!(has(k), "{name}: legend lacks {k}");
            }
            assert!(has("ideal cyclic tour (robots left)") && has("lower bound, any strategy"));
            let attrition = !name.contains("-anone");
            assert_eq!(has("robot lost (attrition)"), attrition, "{name}");
            assert_eq!(
                has("robot lost, 150 s") && has("robot lost, 350 s"),
                attrition,
                "{name}"
            );
        } else if name.contains("bars") {
            assert!(
                has("idleness, last 10 % of the run (s)"),
                "{name}: {texts:?}"
            );
            for k in PAPER_STRATEGIES {
                assert!(has(k), "{name}: legend lacks {k}");
            }
        } else {
            assert!(name.contains("sweep"), "{name}");
            assert!(
                has("messages delivered (%)") && has("idleness (s)"),
                "{texts:?}"
            );
            assert!(has("magec, at the end of the run") && has("magec, time-averaged"));
        }
    }
    assert!(md.contains("## Compared with the paper"));
    for p in plots
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
    {
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            md.contains(&format!("(plots/{name})")),
            "report lacks {name}"
        );
    }

    // Again: every run is found finished and the table is the same.
    let csv = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    let again = experiment(&["--suite", "paper", "--quick", "--out", out_arg]);
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert!(
        text(&again.stdout).contains("0 run now, 64 already finished, 0 failed"),
        "{}",
        text(&again.stdout)
    );
    assert!(
        std::fs::read_to_string(dir.join("runs.csv")).unwrap() == csv,
        "runs.csv changed when rebuilt from the stored runs"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

const SUITE_WITH_A_BAD_MAP: &str = r#"
name = "faulty"
description = "Two good groups and one whose map does not exist."
seeds = [0, 1]
[defaults]
map = "grid"
agents = 3
duration_s = 200.0
[[group]]
name = "good"
strategies = ["cyclic", "sebs"]
conditions = [{ obs_radius_m = "inf", comms = 1.0 }, { obs_radius_m = 40.0, comms = 0.2, burst = 4.0 }]
attrition_s = [[], [100.0]]
plots = ["timeseries", "bars"]
[[group]]
name = "bad"
strategies = ["cyclic"]
maps = ["no-such-map"]
conditions = [{ obs_radius_m = 40.0, comms = 1.0 }]
attrition_s = [[]]
[[group]]
name = "scaling"
strategies = ["magec", "cyclic"]
maps = ["grid", "1r5"]
agents = [1, 2, 3]
conditions = [{ obs_radius_m = 40.0, comms = 1.0 }]
attrition_s = [[]]
plots = ["scaling"]
"#;

#[test]
fn a_run_that_fails_is_reported_and_the_rest_go_on_whatever_the_threads() {
    let suite = scratch("suite").with_extension("toml");
    std::fs::write(&suite, SUITE_WITH_A_BAD_MAP).unwrap();
    let mut tables = Vec::new();
    for jobs in ["1", "2"] {
        let dir = scratch(&format!("faulty-{jobs}"));
        let out = experiment(&[
            "--suite",
            suite.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--jobs",
            jobs,
        ]);
        let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
        assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
        // 2 strategies × 4 settings × 2 seeds, 2 failed, 2 × 2 × 3 × 2 scaling.
        assert!(
            stdout.contains("42 runs: 42 run now, 0 already finished, 2 failed"),
            "{stdout}"
        );
        assert!(stderr.contains("unknown map \"no-such-map\""), "{stderr}");
        assert!(stderr.contains("2 of 42 runs failed"), "{stderr}");
        let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(
            md.contains("## Failed runs") && md.contains("no-such-map"),
            "{md}"
        );
        let records = read_runs_csv(&dir.join("runs.csv")).unwrap();
        assert_eq!(records.len(), 40);
        assert!(records.iter().all(|r| r.map != "no-such-map"));
        let bursty = records.iter().filter(|r| r.burst == Some(4.0)).count();
        assert_eq!(bursty, 8);
        for n in ["scaling-scaling-r40-c100-anone.png", "good-bars.png"] {
            assert!(dir.join("plots").join(n).is_file(), "{n} not drawn");
        }
        tables.push(std::fs::read_to_string(dir.join("runs.csv")).unwrap());
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert_eq!(
        tables[0], tables[1],
        "runs.csv depends on the number of threads"
    );
    let _ = std::fs::remove_file(&suite);
}

#[test]
fn a_bad_suite_is_refused_before_any_run() {
    let dir = scratch("refused");
    let out = experiment(&["--suite", "papr", "--out", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("unknown suite \"papr\""),
        "{}",
        text(&out.stderr)
    );
    assert!(!dir.exists(), "a refused suite wrote {}", dir.display());
}
