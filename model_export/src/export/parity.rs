//! Does the exported file compute what training computed? The ONNX actor
//! run by the onboard runtime (`firmware_agent::policy`, padded plan and
//! all) against the burn actor, on recorded observations.
//!
//! It measures only and must not pass or fail a file: the parity tests hold the
//! thresholds (`model_export/tests/parity.rs`), and `model-export export`
//! prints the report.

use std::sync::Arc;

use burn::tensor::Device;
use burn::tensor::activation::softmax;
use firmware_agent::map::MAX_DEGREE;
use firmware_agent::policy::{Capacity, Model, ObservationView, Policy, Selection};

use super::ExportError;
use super::record::Recording;
use crate::batch::ObsBatch;
use crate::model::Actor;

/// Action probabilities of one observation.
pub type Probabilities = [f32; MAX_DEGREE];

/// The ONNX actor's probabilities for every observation of `recording`,
/// through the onboard runtime with a plan sized for the recording's map.
pub fn onnx_probabilities(
    onnx: &[u8],
    recording: &Recording,
) -> Result<Vec<Probabilities>, ExportError> {
    let capacity = Capacity::for_map(&recording.map, recording.agents);
    let model = Arc::new(Model::from_bytes(onnx, "exported actor", capacity)?);
    let mut policy = Policy::new(model, Selection::Greedy)?;
    recording
        .observations
        .iter()
        .map(|obs| {
            let view = view(obs).ok_or_else(|| {
                ExportError::Calibration("a recorded observation is not a single graph".into())
            })?;
            Ok(*policy.probabilities(&view)?)
        })
        .collect()
}

/// The burn actor's probabilities for every observation of `recording`.
pub fn burn_probabilities(actor: &Actor, recording: &Recording) -> Vec<Probabilities> {
    let device = Device::default();
    let mut batch = ObsBatch::new();
    for obs in &recording.observations {
        batch.extend(obs);
    }
    let p = softmax(actor.logits(&batch, &device), 1)
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_default();
    p.chunks_exact(MAX_DEGREE)
        .map(|c| c.try_into().unwrap_or([0.0; MAX_DEGREE]))
        .collect()
}

/// A single-graph batch as the runtime's input view.
pub fn view(obs: &ObsBatch) -> Option<ObservationView<'_>> {
    if obs.graphs != 1 {
        return None;
    }
    Some(ObservationView {
        nodes: obs.nodes,
        node_features: &obs.node_features,
        edge_source: &obs.edge_source,
        edge_target: &obs.edge_target,
        edge_features: &obs.edge_features,
        action_rows: obs.action_rows.as_slice().try_into().ok()?,
        action_mask: obs.action_mask.as_slice().try_into().ok()?,
    })
}

/// The most probable slot (lowest among equals), as `Selection::Greedy`.
pub fn greedy(p: &Probabilities) -> usize {
    (0..MAX_DEGREE).fold(0, |best, a| if p[a] > p[best] { a } else { best })
}

/// Largest absolute difference between two probability lists.
pub fn max_abs_diff(a: &[Probabilities], b: &[Probabilities]) -> f32 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f32::max)
}

/// Fraction of observations where the two lists pick the same greedy action.
pub fn greedy_agreement(a: &[Probabilities], b: &[Probabilities]) -> f64 {
    let same = a
        .iter()
        .zip(b)
        .filter(|(x, y)| greedy(x) == greedy(y))
        .count();
    same as f64 / a.len().max(1) as f64
}

/// One map's comparison of a file with the burn actor.
#[derive(Clone, Debug)]
pub struct ParityRow {
    pub map: String,
    pub observations: usize,
    pub max_abs_diff: f32,
    pub greedy_agreement: f64,
}

/// Every map's comparison.
#[derive(Clone, Debug)]
pub struct ParityReport(pub Vec<ParityRow>);

impl std::fmt::Display for ParityReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "parity with the burn actor (probabilities through firmware_agent::policy):"
        )?;
        for r in &self.0 {
            writeln!(
                f,
                "  {:<14} {:>5} observations  max |Δp| {:.2e}  same greedy action {:.2} %",
                r.map,
                r.observations,
                r.max_abs_diff,
                100.0 * r.greedy_agreement
            )?;
        }
        Ok(())
    }
}

/// Compares the file `onnx` with `actor` on every recording.
pub fn check(
    actor: &Actor,
    onnx: &[u8],
    recordings: &[Recording],
) -> Result<ParityReport, ExportError> {
    recordings
        .iter()
        .map(|r| {
            let ours = onnx_probabilities(onnx, r)?;
            let theirs = burn_probabilities(actor, r);
            Ok(ParityRow {
                map: r.map.name().to_string(),
                observations: ours.len(),
                max_abs_diff: max_abs_diff(&ours, &theirs),
                greedy_agreement: greedy_agreement(&ours, &theirs),
            })
        })
        .collect::<Result<_, _>>()
        .map(ParityReport)
}
