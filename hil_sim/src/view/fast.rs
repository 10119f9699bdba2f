//! `hil-sim run --record FILE.mcap`: the fast world's run as a recording
//! with the live view's channels, so it opens in Foxglove like a SIL run.
//!
//! Owns the mapping from the world's ground truth to the view (poses,
//! goals, losses, the true last visits) at [`RECORD_PERIOD_S`] of simulated
//! time. The fast world has no radio frames, so the recording has no raw
//! frame channels; its log times are simulated nanoseconds.
//!
//! It reads the world through a shared reference between steps and must not
//! change it; a fast run is only recorded, never served live.

use std::path::Path;

use firmware_agent::map::Map;
use proto::{AgentId, NodeId};

use super::channels::Viewer;
use super::frames::{FleetEvent, Level};
use super::scale::IdlenessScale;
use super::sinks;
use super::state::FleetView;
use crate::scenario::{RunOutput, Scenario};
use crate::world::World;

/// Poses and the scene at 10 Hz of simulated time.
pub const RECORD_PERIOD_S: f64 = 0.1;

/// Runs `scenario` on `map`, recording it to `path`.
pub fn record_run(
    scenario: &Scenario,
    map: Map,
    record_series: bool,
    path: &Path,
    scale: IdlenessScale,
) -> Result<RunOutput, String> {
    // Frames are never read here; any key verifies nothing.
    let key = proto::FleetKey::new(&[0; 32]).map_err(|e| format!("{e:?}"))?;
    let viewer = Viewer::new(FleetView::new(map.clone(), scenario.agents), 0, key, scale);
    let mcap = sinks::record(viewer.context(), path).map_err(|e| e.to_string())?;
    let run = std::collections::BTreeMap::from([
        (
            "scenario".to_string(),
            serde_json::to_string(scenario).unwrap_or_default(),
        ),
        ("harness".to_string(), "hil-sim run".to_string()),
    ]);
    sinks::run_metadata(&mcap, path, run, &map).map_err(|e| e.to_string())?;
    let mut lost = vec![false; scenario.agents];
    let mut watch = |w: &World<'_>| show(&viewer, w, &mut lost);
    let out = scenario
        .run_watched(map, record_series, Some((RECORD_PERIOD_S, &mut watch)))
        .map_err(|e| e.to_string())?;
    sinks::close(mcap, path).map_err(|e| e.to_string())?;
    Ok(out)
}

/// The world now, into the view and out on every channel.
fn show(viewer: &Viewer, w: &World<'_>, lost: &mut [bool]) {
    let t = w.now();
    let log_ns = (t.max(0.0) * 1e9) as u64;
    let map = w.map();
    let mut gone = Vec::new();
    viewer.update(|v| {
        v.advance(t);
        for u in 0..map.node_count() {
            v.visit(u as NodeId, w.truth().last_visit(u));
        }
        for (i, was_lost) in lost.iter_mut().enumerate().take(w.robots()) {
            let id = i as AgentId;
            let (from, to, _) = w.location(i);
            let p = w.position(i);
            let d = map.position(to) - map.position(from);
            let heading = if d.norm() > 0.0 {
                d.y.atan2(d.x)
            } else {
                v.robots()[i].heading_rad
            };
            v.pose(id, p.x, p.y, heading, t);
            v.goal(id, to);
            if !w.is_alive(i) && !*was_lost {
                *was_lost = true;
                v.set_lost(id, true);
                gone.push(id);
            }
        }
    });
    for id in gone {
        let ev = FleetEvent {
            time_s: t,
            level: Level::Warning,
            source: format!("agent-{id}"),
            text: format!("agent {id} lost: attrition"),
        };
        viewer.event(ev, log_ns);
    }
    viewer.publish(log_ns);
}
