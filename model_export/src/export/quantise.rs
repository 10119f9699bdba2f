//! int8 quantisation: weights per output column (symmetric), activations per
//! tensor (asymmetric uint8) with ranges calibrated by running the f32 graph
//! (with its probe outputs) through tract on recorded observations.
//!
//! It must not record the observations it calibrates on (`record` does) nor
//! choose which products go int8: `export`'s `quantisable` and graph writer do.

use firmware_agent::map::MAX_DEGREE;
use firmware_agent::observation::{EDGE_FEATURES, NODE_FEATURES};
use firmware_agent::policy;
use tract_onnx::prelude::*;

use super::{ExportError, Mode, actor_graph, contract};
use crate::batch::ObsBatch;
use crate::model::{Actor, validate_batch};

/// The range an activation tensor took on the calibration set.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActivationRange {
    pub lo: f32,
    pub hi: f32,
}

impl ActivationRange {
    /// uint8 scale and zero point covering the range (0 included, so that
    /// a zero, e.g. after ReLU, is represented exactly).
    pub fn uint8_params(&self) -> (f32, u8) {
        let lo = self.lo.min(0.0);
        let hi = self.hi.max(0.0);
        let scale = if hi > lo { (hi - lo) / 255.0 } else { 1.0 };
        let zero = (-lo / scale).round().clamp(0.0, 255.0) as u8;
        (scale, zero)
    }
}

/// Activation ranges, one per quantisable product in graph order.
///
/// They are computed with tract's f32 kernels, which tract picks per CPU
/// (vendor and vector extensions), so two machines can record ranges that
/// differ in their last bits. The int8 file is therefore a function of the
/// checkpoint *and* its ranges: the ranges are saved beside the file
/// ([`Calibration::save`]) and an export from the checkpoint with the saved
/// ranges reproduces the file bit for bit on any machine.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Calibration {
    pub ranges: Vec<ActivationRange>,
    /// What it was computed from (written into the file's metadata).
    pub description: String,
}

impl Calibration {
    /// Writes the ranges as JSON (f32 values round-trip exactly).
    pub fn save(&self, path: &std::path::Path) -> Result<(), ExportError> {
        let json = serde_json::to_string_pretty(self)
            .map_err(|e| ExportError::Calibration(format!("{}: {e}", path.display())))?;
        std::fs::write(path, json + "\n").map_err(|source| ExportError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads ranges written by [`Calibration::save`]; every bound must be
    /// finite with `lo ≤ hi`.
    pub fn load(path: &std::path::Path) -> Result<Calibration, ExportError> {
        let text = std::fs::read_to_string(path).map_err(|source| ExportError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let c: Calibration = serde_json::from_str(&text)
            .map_err(|e| ExportError::Calibration(format!("{}: {e}", path.display())))?;
        if let Some(k) = c
            .ranges
            .iter()
            .position(|r| !(r.lo.is_finite() && r.hi.is_finite() && r.lo <= r.hi))
        {
            return Err(ExportError::Calibration(format!(
                "{}: range {k} is not finite with lo ≤ hi",
                path.display()
            )));
        }
        Ok(c)
    }
}

/// Where the ranges of an int8 file are kept: beside it,
/// `NAME.ranges.json` for `NAME.onnx`.
pub fn ranges_path(onnx: &std::path::Path) -> std::path::PathBuf {
    onnx.with_extension("ranges.json")
}

/// A weight matrix quantised per output column.
pub struct QuantisedWeights {
    /// `k × n`, row-major.
    pub values: Vec<i8>,
    /// One per column: `w ≈ scale · q`.
    pub scales: Vec<f32>,
}

/// Symmetric per-column int8 (±127, zero point 0) of a `k × n` matrix.
pub fn per_column(weight: &[f32], k: usize, n: usize) -> QuantisedWeights {
    let scales: Vec<f32> = (0..n)
        .map(|j| {
            let m = (0..k)
                .map(|i| weight[i * n + j].abs())
                .fold(0.0f32, f32::max);
            if m > 0.0 { m / 127.0 } else { 1.0 }
        })
        .collect();
    let values = weight
        .iter()
        .enumerate()
        .map(|(i, &w)| (w / scales[i % n]).round().clamp(-127.0, 127.0) as i8)
        .collect();
    QuantisedWeights { values, scales }
}

/// Runs the actor's probe graph on every observation and keeps each probed
/// tensor's minimum and maximum. (Clipping at a percentile was tried and
/// did no better on the recorded patrols; see the `export` module.)
pub fn calibrate(
    actor: &Actor,
    observations: &[ObsBatch],
    description: String,
) -> Result<Calibration, ExportError> {
    if observations.is_empty() {
        return Err(ExportError::Calibration("no observations".into()));
    }
    let proto = actor_graph(actor, Mode::Probe, &[])?;
    let plan = tract_onnx::onnx()
        .model_for_proto_model(&proto)
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .map_err(|e| ExportError::Calibration(format!("tract: {e:#}")))?;
    let mut ranges: Vec<ActivationRange> = Vec::new();
    for (k, obs) in observations.iter().enumerate() {
        let outputs = run_batch(&plan, obs)
            .map_err(|e| ExportError::Calibration(format!("observation {k}: {e}")))?;
        let probes = &outputs[contract::OUTPUTS.len()..];
        if ranges.is_empty() {
            ranges = vec![
                ActivationRange {
                    lo: f32::INFINITY,
                    hi: f32::NEG_INFINITY
                };
                probes.len()
            ];
        }
        for (r, t) in ranges.iter_mut().zip(probes) {
            for &v in t {
                r.lo = r.lo.min(v);
                r.hi = r.hi.max(v);
            }
        }
    }
    Ok(Calibration {
        ranges,
        description,
    })
}

/// Runs a plan with symbolic sizes on a host batch: every output, flat.
pub fn run_batch(plan: &Arc<TypedSimplePlan>, obs: &ObsBatch) -> Result<Vec<Vec<f32>>, String> {
    validate_batch(obs).map_err(|e| e.to_string())?;
    let rows = obs.nodes;
    let slots = policy::most_incoming(&obs.edge_target, rows);
    let mut sources = vec![0i64; slots * rows];
    let mut feature_sums = vec![0f32; rows * EDGE_FEATURES];
    let mut filled = vec![0usize; rows];
    policy::incoming(
        &obs.edge_source,
        &obs.edge_target,
        &obs.edge_features,
        rows,
        slots,
        policy::IncomingTables {
            sources: &mut sources,
            feature_sums: &mut feature_sums,
        },
        &mut filled,
    )
    .map_err(|e| e.to_string())?;
    let t = |r: TractResult<Tensor>| r.map_err(|e| format!("{e:#}"));
    let inputs: TVec<TValue> = tvec![
        t(Tensor::from_shape(
            &[rows, NODE_FEATURES],
            &obs.node_features
        ))?
        .into(),
        t(Tensor::from_shape(&[rows, EDGE_FEATURES], &feature_sums))?.into(),
        t(Tensor::from_shape(&[slots, rows], &sources))?.into(),
        t(Tensor::from_shape(
            &[obs.graphs, MAX_DEGREE],
            &obs.action_rows
        ))?
        .into(),
        t(Tensor::from_shape(
            &[obs.graphs, MAX_DEGREE],
            &obs.action_mask
        ))?
        .into(),
    ];
    let outputs = plan.run(inputs).map_err(|e| format!("{e:#}"))?;
    outputs
        .iter()
        .map(|o| {
            o.try_as_plain_ram()
                .and_then(|v| v.as_slice::<f32>().map(<[f32]>::to_vec))
                .map_err(|e| format!("{e:#}"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_column_scales_each_column_to_127() {
        // Columns: [1, -2], [0.5, 0.25], [0, 0].
        let w = [1.0, 0.5, 0.0, -2.0, 0.25, 0.0];
        let q = per_column(&w, 2, 3);
        assert_eq!(q.scales, vec![2.0 / 127.0, 0.5 / 127.0, 1.0]);
        assert_eq!(q.values, vec![64, 127, 0, -127, 64, 0]);
    }

    #[test]
    fn uint8_params_cover_the_range_and_zero() {
        let (s, z) = ActivationRange { lo: 0.0, hi: 2.55 }.uint8_params();
        assert!((s - 0.01).abs() < 1e-7);
        assert_eq!(z, 0);
        let (s, z) = ActivationRange { lo: -1.0, hi: 3.0 }.uint8_params();
        assert!((s - 4.0 / 255.0).abs() < 1e-7);
        assert_eq!(z, 64); // 63.75 rounded: -1 maps to 0 within half a step
        // A range away from zero still includes it.
        let (_, z) = ActivationRange { lo: 1.0, hi: 2.0 }.uint8_params();
        assert_eq!(z, 0);
    }
}
