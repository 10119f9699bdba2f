//! The onboard runtime of MAGEC's actor: an ONNX file (written by
//! `model_export export`) run by tract, never by the training framework.
//!
//! [`Model`] loads, checks and optimises the file once at start-up;
//! [`Policy`] runs it for one robot. The plan is built for fixed, padded
//! sizes ([`Capacity`]: this map's nodes plus one agent node per fleet member
//! and one spare row, and the most edges a row can receive), so the input
//! tensors are allocated once and each decision only overwrites them.
//! The observation's edges do not reach the graph as such: [`incoming`]
//! turns them into each row's incoming sources and the sum of its incoming
//! edges' features (`contract`). Padding is exact, not approximate: unused
//! rows have zero features and receive nothing, and every row's unused
//! incoming slots point at the zero row the graph appends to the node
//! states, so every real row sums exactly its real edges.

mod check;
mod model;
mod operators;
mod profile;

pub mod contract;

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tract_onnx::prelude::*;

pub use model::{MAX_MODEL_BYTES, Model, ModelInfo, Precision};
pub use profile::{NodeTime, Profile};

use crate::map::{MAX_DEGREE, Map};
use crate::observation::{EDGE_FEATURES, NODE_FEATURES, Observation};

/// The actors shipped in `models/` (built into the binary, as the maps are):
/// name and file bytes. `magec-lean-int8` is the default onboard policy.
pub const SHIPPED_MODELS: &[(&str, &[u8])] = &[
    (
        "magec-lean-int8",
        include_bytes!("../../../models/magec-lean-int8.onnx"),
    ),
    (
        "magec-lean",
        include_bytes!("../../../models/magec-lean.onnx"),
    ),
];

/// The default onboard policy.
pub const DEFAULT_MODEL: &str = "magec-lean-int8";

/// Loads a shipped actor by name, or else the ONNX file at `name_or_path`.
pub fn load(name_or_path: &str, capacity: Capacity) -> Result<Model, PolicyError> {
    match SHIPPED_MODELS.iter().find(|(n, _)| *n == name_or_path) {
        Some((name, bytes)) => Model::from_bytes(bytes, &format!("models/{name}.onnx"), capacity),
        None => Model::load(std::path::Path::new(name_or_path), capacity),
    }
}

/// The bytes of a shipped actor by name, or else of the file at
/// `name_or_path` (what [`load`] would load).
pub fn model_bytes(name_or_path: &str) -> std::io::Result<std::borrow::Cow<'static, [u8]>> {
    match SHIPPED_MODELS.iter().find(|(n, _)| *n == name_or_path) {
        Some((_, bytes)) => Ok(std::borrow::Cow::Borrowed(bytes)),
        None => std::fs::read(name_or_path).map(std::borrow::Cow::Owned),
    }
}

/// Padded input sizes of a plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Capacity {
    /// Rows, the spare row included.
    pub nodes: usize,
    /// Incoming-edge slots per row (`S` of `incoming_sources`).
    pub slots: usize,
}

impl Capacity {
    /// Room for any observation on `map` with up to `agents` agent nodes
    /// (the ego and its peers). An agent node links, both ways, to the node
    /// it stands at and to that node's neighbours (an agent on an edge has
    /// two links, never more). So a map node receives at most its degree
    /// plus one link per agent, and an agent node at most `1 + max_degree`.
    pub fn for_map(map: &Map, agents: usize) -> Capacity {
        let n = map.node_count();
        let max_degree = (0..n).map(|u| map.degree(u as u16)).max().unwrap_or(0);
        let links = 1 + max_degree.max(1);
        Capacity {
            nodes: n + agents + 1,
            slots: (max_degree + agents).max(links),
        }
    }
}

/// The tables [`incoming`] writes: `sources`, `[slots, rows]` (slot-major,
/// the `incoming_sources` input), and `feature_sums`, `[rows,
/// EDGE_FEATURES]` (`incoming_edge_features`).
pub struct IncomingTables<'a> {
    pub sources: &'a mut [i64],
    pub feature_sums: &'a mut [f32],
}

/// Writes the graph's two edge inputs from a list of directed edges
/// (`source`, `target`: rows; `features`: `EDGE_FEATURES` per edge): slot
/// `s` of row `i` holds the source of the `s`-th edge that ends at `i`, in
/// edge order, and `rows` (the zero row the graph appends) in every unused
/// slot; row `i`'s feature sum adds its incoming edges' features in edge
/// order. `filled` is scratch of at least `rows` entries. Fails, leaving the
/// tables unspecified, if an edge end is not a row or a row receives more
/// than `slots` edges.
pub fn incoming(
    source: &[i64],
    target: &[i64],
    features: &[f32],
    rows: usize,
    slots: usize,
    tables: IncomingTables<'_>,
    filled: &mut [usize],
) -> Result<(), PolicyError> {
    let IncomingTables {
        sources,
        feature_sums,
    } = tables;
    if sources.len() != rows * slots
        || feature_sums.len() != rows * EDGE_FEATURES
        || filled.len() < rows
        || source.len() != target.len()
        || features.len() != target.len() * EDGE_FEATURES
    {
        return Err(PolicyError::Observation(format!(
            "incoming tables of {} slots and {} sums for {rows} rows of {slots}, from {} sources, \
             {} targets and {} edge features",
            sources.len(),
            feature_sums.len(),
            source.len(),
            target.len(),
            features.len()
        )));
    }
    sources.fill(rows as i64);
    feature_sums.fill(0.0);
    filled[..rows].fill(0);
    let row_of = |e: usize, end: &str, r: i64| {
        usize::try_from(r)
            .ok()
            .filter(|&r| r < rows)
            .ok_or_else(|| PolicyError::Observation(format!("edge {e} {end} at row {r}")))
    };
    for (e, ((&s, &t), f)) in source
        .iter()
        .zip(target)
        .zip(features.chunks_exact(EDGE_FEATURES))
        .enumerate()
    {
        let from = row_of(e, "starts", s)?;
        let row = row_of(e, "ends", t)?;
        let slot = filled[row];
        if slot == slots {
            return Err(PolicyError::Observation(format!(
                "row {row} receives more than the plan's {slots} edges"
            )));
        }
        sources[slot * rows + row] = from as i64;
        for (sum, v) in feature_sums[row * EDGE_FEATURES..][..EDGE_FEATURES]
            .iter_mut()
            .zip(f)
        {
            *sum += v;
        }
        filled[row] += 1;
    }
    Ok(())
}

/// The most edges any of `rows` rows receives (at least 1): the slots a
/// table for exactly these edges needs.
pub fn most_incoming(targets: &[i64], rows: usize) -> usize {
    let mut count = vec![0usize; rows];
    for &t in targets {
        if let Some(c) = usize::try_from(t).ok().and_then(|r| count.get_mut(r)) {
            *c += 1;
        }
    }
    count.into_iter().max().unwrap_or(0).max(1)
}

/// Why a model cannot be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{origin}: {problem}")]
    Decode { origin: String, problem: String },
    #[error("{origin}: metadata {key}: {problem}")]
    Metadata {
        origin: String,
        key: &'static str,
        problem: String,
    },
    #[error(
        "{origin}: the model was exported for observation version {found}; this agent builds version {expected} (re-export it from a checkpoint trained on version {expected})"
    )]
    ObservationVersion {
        origin: String,
        found: u32,
        expected: u32,
    },
    #[error("{origin}: not a usable actor graph: {problem}")]
    Graph { origin: String, problem: String },
    #[error("observation does not fit the plan: {0}")]
    Observation(String),
    #[error("inference failed: {0}")]
    Run(String),
}

/// How the action is chosen from the probabilities.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selection {
    /// The most probable action (the lowest slot among equals).
    Greedy,
    /// A draw from the distribution, from a seeded generator.
    Sample { seed: u64 },
}

/// One graph's actor input, borrowed: what [`Policy::probabilities`] reads.
/// [`Observation::view`] gives it for the builder's buffers.
#[derive(Clone, Copy, Debug)]
pub struct ObservationView<'a> {
    pub nodes: usize,
    /// `nodes × NODE_FEATURES`.
    pub node_features: &'a [f32],
    pub edge_source: &'a [i64],
    pub edge_target: &'a [i64],
    /// `edges × EDGE_FEATURES`.
    pub edge_features: &'a [f32],
    pub action_rows: &'a [i64; MAX_DEGREE],
    pub action_mask: &'a [bool; MAX_DEGREE],
}

impl Observation {
    /// The meaningful part of the buffers.
    pub fn view(&self) -> ObservationView<'_> {
        ObservationView {
            nodes: self.nodes,
            node_features: &self.node_features[..self.nodes * NODE_FEATURES],
            edge_source: &self.edge_source[..self.edges],
            edge_target: &self.edge_target[..self.edges],
            edge_features: &self.edge_features[..self.edges * EDGE_FEATURES],
            action_rows: &self.action_rows,
            action_mask: &self.action_mask,
        }
    }
}

/// One robot's runner of a [`Model`]: its own tract state and input
/// tensors, filled in place at every decision.
pub struct Policy {
    model: Arc<Model>,
    state: TypedSimpleState,
    /// In [`contract::INPUTS`] order. Held here between runs; tract gets a
    /// second reference during a run and drops it at its end, so the next
    /// decision can write them again without allocating.
    inputs: [Arc<Tensor>; 5],
    /// Scratch of [`incoming`], one count per row.
    filled: Vec<usize>,
    probabilities: [f32; MAX_DEGREE],
    selection: Selection,
    rng: ChaCha8Rng,
}

impl std::fmt::Debug for Policy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Policy")
            .field("capacity", &self.model.capacity())
            .field("selection", &self.selection)
            .finish()
    }
}

impl Policy {
    /// Allocates the state and the input tensors.
    pub fn new(model: Arc<Model>, selection: Selection) -> Result<Policy, PolicyError> {
        let Capacity { nodes, slots } = model.capacity();
        let state =
            TypedSimpleState::new(&model.plan).map_err(|e| PolicyError::Run(format!("{e:#}")))?;
        let zeros = |dt: DatumType, shape: &[usize]| {
            Arc::new(Tensor::zero_dt(dt, shape).expect("plain datum type"))
        };
        let inputs = [
            zeros(DatumType::F32, &[nodes, NODE_FEATURES]),
            zeros(DatumType::F32, &[nodes, EDGE_FEATURES]),
            zeros(DatumType::I64, &[slots, nodes]),
            zeros(DatumType::I64, &[1, MAX_DEGREE]),
            zeros(DatumType::Bool, &[1, MAX_DEGREE]),
        ];
        let seed = match selection {
            Selection::Greedy => 0,
            Selection::Sample { seed } => seed,
        };
        Ok(Policy {
            model,
            state,
            inputs,
            filled: vec![0; nodes],
            probabilities: [0.0; MAX_DEGREE],
            selection,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The chosen action slot for `obs` (an index into the ego node's
    /// neighbours).
    pub fn decide(&mut self, obs: &Observation) -> Result<usize, PolicyError> {
        self.decide_view(&obs.view())
    }

    /// As [`decide`](Policy::decide), for a borrowed input.
    pub fn decide_view(&mut self, obs: &ObservationView) -> Result<usize, PolicyError> {
        self.probabilities(obs)?;
        let p = &self.probabilities;
        let valid = |a: usize| obs.action_mask[a];
        let choice = match self.selection {
            Selection::Greedy => (0..MAX_DEGREE).filter(|&a| valid(a)).fold(
                None,
                |best: Option<usize>, a| match best {
                    Some(b) if p[b] >= p[a] => Some(b),
                    _ => Some(a),
                },
            ),
            Selection::Sample { .. } => {
                let total: f32 = (0..MAX_DEGREE).filter(|&a| valid(a)).map(|a| p[a]).sum();
                let mut draw = self.rng.random::<f32>() * total;
                let mut last = None;
                let mut chosen = None;
                for a in (0..MAX_DEGREE).filter(|&a| valid(a)) {
                    last = Some(a);
                    if draw < p[a] {
                        chosen = Some(a);
                        break;
                    }
                    draw -= p[a];
                }
                chosen.or(last)
            }
        };
        choice.ok_or_else(|| PolicyError::Observation("no valid action slot".into()))
    }

    /// The action probabilities for `obs` (masked slots 0).
    pub fn probabilities(
        &mut self,
        obs: &ObservationView,
    ) -> Result<&[f32; MAX_DEGREE], PolicyError> {
        self.set_inputs(obs)?;
        self.run()?;
        Ok(&self.probabilities)
    }

    /// Writes `obs` into the padded input tensors (the first half of
    /// [`probabilities`](Policy::probabilities); public so that its cost and
    /// allocations can be measured apart from tract's run).
    pub fn set_inputs(&mut self, obs: &ObservationView) -> Result<(), PolicyError> {
        let Capacity {
            nodes: cap_n,
            slots,
        } = self.model.capacity();
        let misfit = |what: String| Err(PolicyError::Observation(what));
        if obs.nodes == 0 || obs.nodes >= cap_n {
            return misfit(format!(
                "{} rows; the plan holds 1..{}",
                obs.nodes,
                cap_n - 1
            ));
        }
        if obs.node_features.len() != obs.nodes * NODE_FEATURES {
            return misfit("buffer lengths disagree with the row count".into());
        }
        // Edge ends are checked against the plan's rows by `incoming`; the
        // observation's own rows are the tighter bound.
        let in_range = |i: &i64| (0..obs.nodes as i64).contains(i);
        if !obs
            .edge_source
            .iter()
            .chain(obs.edge_target)
            .chain(obs.action_rows)
            .all(in_range)
        {
            return misfit("an edge end or action row is not a row of the observation".into());
        }
        let [nf, edge_sums, sources, rows, mask] = &mut self.inputs;
        let run_err = |e: TractError| PolicyError::Run(format!("{e:#}"));
        write(nf, |t: &mut [f32]| {
            t[..obs.node_features.len()].copy_from_slice(obs.node_features);
            t[obs.node_features.len()..].fill(0.0);
        })
        .map_err(run_err)?;
        // Both tables at once, in place (as `write` does for one).
        let mut sums = Arc::make_mut(edge_sums)
            .try_as_plain_ram_mut()
            .map_err(run_err)?;
        let mut table = Arc::make_mut(sources)
            .try_as_plain_ram_mut()
            .map_err(run_err)?;
        let tables = IncomingTables {
            sources: table.as_slice_mut::<i64>().map_err(run_err)?,
            feature_sums: sums.as_slice_mut::<f32>().map_err(run_err)?,
        };
        incoming(
            obs.edge_source,
            obs.edge_target,
            obs.edge_features,
            cap_n,
            slots,
            tables,
            &mut self.filled,
        )?;
        write(rows, |t: &mut [i64]| t.copy_from_slice(obs.action_rows)).map_err(run_err)?;
        write(mask, |t: &mut [bool]| t.copy_from_slice(obs.action_mask)).map_err(run_err)?;
        Ok(())
    }

    /// One pass of the plan; copies the probabilities out.
    fn run(&mut self) -> Result<(), PolicyError> {
        self.run_with(tract_onnx::tract_core::plan::eval)
    }

    /// [`run`](Policy::run) with `eval` evaluating each node (tract's own,
    /// or a wrapper of it: [`profile`](Policy::profile)).
    fn run_with<E>(&mut self, eval: E) -> Result<(), PolicyError>
    where
        E: for<'a, 'b, 'c> FnMut(
            &'a tract_onnx::tract_core::plan::EvalContext<'a>,
            Option<&'b mut (dyn tract_onnx::tract_core::ops::OpState + 'static)>,
            &'c TypedNode,
            TVec<TValue>,
        ) -> TractResult<TVec<TValue>>,
    {
        let run_err = |e: TractError| PolicyError::Run(format!("{e:#}"));
        for (k, t) in self.inputs.iter().enumerate() {
            self.state
                .set_input(k, TValue::from_const(t.clone()))
                .map_err(run_err)?;
        }
        // Behind `catch_unwind`, as loading is: a file that loads can still
        // make tract panic when it runs (where panics unwind, that is an
        // error, and MAGEC falls back for the decision).
        let (state, probabilities) = (&mut self.state, &mut self.probabilities);
        let result = guarded(|| {
            state.exec_plan_with_eval(eval)?;
            let out = state.output(0)?;
            let view = out.try_as_plain_ram()?;
            let p = view.as_slice::<f32>()?;
            if p.len() != MAX_DEGREE {
                return Err(TractError::msg(format!(
                    "{} probabilities, expected {MAX_DEGREE}",
                    p.len()
                )));
            }
            probabilities.copy_from_slice(p);
            Ok(())
        });
        // Always end the turn, so tract lets go of the inputs.
        let reset = guarded(|| self.state.reset_turn());
        result.and(reset).map_err(run_err)
    }
}

/// `f`, with a panic inside it turned into an error.
fn guarded<R>(f: impl FnOnce() -> TractResult<R>) -> TractResult<R> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|panic| {
        Err(TractError::msg(format!(
            "tract panicked: {}",
            model::panic_message(&panic)
        )))
    })
}

/// Overwrites tensor `t` in place through `f`. `make_mut` copies only if
/// tract still held the tensor, which `Policy::run` rules out by ending
/// every turn.
fn write<D: Datum, R>(t: &mut Arc<Tensor>, f: impl FnOnce(&mut [D]) -> R) -> TractResult<R> {
    let mut view = Arc::make_mut(t).try_as_plain_ram_mut()?;
    Ok(f(view.as_slice_mut::<D>()?))
}
