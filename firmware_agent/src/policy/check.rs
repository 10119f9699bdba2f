//! The actor graph, checked on our side before tract sees it.
//!
//! tract trusts its input in places: an index, an axis, a length or a name
//! that a well-formed ONNX file cannot have makes it panic (found by `cargo
//! fuzz`, `fuzz/README.md`): a slice index out of bounds while it folds a
//! constant `Gather`, or while it runs one whose indices are not row ids of
//! its data; an `Unsqueeze` axis past the output's rank; a `Range` of
//! negative length (an `assert!`); a graph output no node produces.
//! (`Unsqueeze`, `Range`, `Shape` and `Equal` built format 1's incidence
//! matrix; no exporter writes them now, so they are refused outright.) The
//! loader's and the runner's `catch_unwind` guards catch those where panics
//! unwind, but the robot's build aborts on a panic (`[profile.onboard]`), so
//! a file that would reach them is refused here, with an error that says
//! why. So is a weight that is not a finite number, which no exporter
//! writes: it makes tract's `QuantizeLinear` overflow an `i32` when the plan
//! runs.
//!
//! The check walks the nodes in file order (ONNX requires topological
//! order) and knows every tensor's rank, where they are constant its
//! dimensions and integer values, and which tensors are laid out by node
//! rows: `N`, the rows of `node_features`, is what the runtime's row ids
//! (`action_rows`, which `Policy` checks against the observation) index,
//! and `N + 1`, the rows with one row appended, is what its padded row ids
//! (`incoming_sources`, which `Policy` writes itself, in `0..=N`) index. It
//! accepts exactly the operators the exporter writes
//! (`model_export::export`), each with its number of inputs and outputs, and
//! checks every axis, index, shape and range operand that tract would use
//! unchecked; a `Gather` with indices that are not constant must take row
//! ids from a tensor of `N` rows, or padded row ids from a tensor of `N`
//! rows with one row concatenated, as the exporter's do. It is no second type checker:
//! other dimensions are left to tract, which reports a mismatch as an
//! error.
//!
//! It only checks the decoded protobuf and must not change it: reading the
//! file, checking the metadata and the interface against `contract`, and
//! building tract's plan are `model`'s.

use std::collections::HashMap;

use tract_onnx::pb;
use tract_onnx::pb::tensor_proto::DataType;

/// Most nodes plus initializers a graph may have (the shipped actors have a
/// few hundred).
const MAX_ITEMS: usize = 10_000;

/// Default-domain opsets accepted (the exporter writes 17; from 13 on,
/// `ReduceSum` takes its axes as an input).
const OPSETS: std::ops::RangeInclusive<i64> = 13..=21;

/// The operators the exporter writes, each with the fewest and most inputs
/// it writes them with: exactly what `operators` registers with tract (a
/// test there holds the two lists equal).
pub(super) const OPERATORS: [(&str, usize, usize); 16] = [
    ("Add", 2, 2),
    ("Cast", 1, 1),
    ("Concat", 1, usize::MAX),
    ("DequantizeLinear", 2, 2),
    ("Gather", 2, 2),
    ("Identity", 1, 1),
    ("LayerNormalization", 3, 3),
    ("MatMul", 2, 2),
    ("MatMulInteger", 3, 3),
    ("Mul", 2, 2),
    ("QuantizeLinear", 3, 3),
    ("ReduceSum", 2, 2),
    ("Relu", 1, 1),
    ("Reshape", 2, 2),
    ("Softmax", 1, 1),
    ("Where", 3, 3),
];

/// What is known of a tensor while walking the graph.
#[derive(Clone, Debug, Default)]
struct Known {
    rank: usize,
    /// Every dimension, when all are constant.
    dims: Option<Vec<i64>>,
    /// The values of a constant integer tensor (row-major).
    ints: Option<Vec<i64>>,
    /// Its first dimension is `N`, the rows of `node_features`.
    rows: bool,
    /// Its first dimension is 1.
    single: bool,
    /// An integer tensor whose every value is a row id, in `0..N`.
    row_ids: bool,
    /// Its first dimension is `N + 1`: `N` rows and one more.
    padded_rows: bool,
    /// An integer tensor whose every value is a padded row id, in `0..=N`.
    padded_row_ids: bool,
    /// Its second dimension is `N` (a tensor laid out slot by slot).
    slot_major: bool,
}

impl Known {
    fn of_rank(rank: usize) -> Known {
        Known {
            rank,
            ..Known::default()
        }
    }
}

/// Checks `proto`'s graph, whose inputs and outputs are already the
/// contract's by name, type and rank (`check_interface`). The error names
/// the node or tensor.
pub(super) fn check_graph(proto: &pb::ModelProto) -> Result<(), String> {
    let opset = proto
        .opset_import
        .iter()
        .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
        .map(|o| o.version)
        .ok_or("no default-domain opset")?;
    if !OPSETS.contains(&opset) {
        return Err(format!(
            "opset {opset}; this build reads {}..={}",
            OPSETS.start(),
            OPSETS.end()
        ));
    }
    let graph = proto.graph.as_ref().ok_or("no graph")?;
    if graph.node.len() + graph.initializer.len() > MAX_ITEMS {
        return Err(format!("more than {MAX_ITEMS} nodes and weights"));
    }
    let mut known: HashMap<&str, Known> = HashMap::new();
    for input in &graph.input {
        let rank = input
            .r#type
            .as_ref()
            .and_then(|t| t.value.as_ref())
            .and_then(|pb::type_proto::Value::TensorType(t)| t.shape.as_ref())
            .map_or(0, |s| s.dim.len());
        let mut k = Known::of_rank(rank);
        match input.name.as_str() {
            "node_features" | "incoming_edge_features" => k.rows = true,
            "action_rows" => k.row_ids = true,
            "incoming_sources" => {
                k.padded_row_ids = true;
                k.slot_major = true;
            }
            _ => {}
        }
        define(&mut known, &input.name, k)?;
    }
    for t in &graph.initializer {
        let k = initializer(t).map_err(|e| format!("weight {:?}: {e}", t.name))?;
        // An initializer may also be listed as a graph input (a default
        // value); the initializer's facts win.
        known.insert(&t.name, k);
    }
    for (i, node) in graph.node.iter().enumerate() {
        let out = check_node(node, &known)
            .map_err(|e| format!("node {i} ({} {:?}): {e}", node.op_type, node.name))?;
        define(&mut known, &node.output[0], out)?;
    }
    for output in &graph.output {
        let k = known
            .get(output.name.as_str())
            .ok_or_else(|| format!("output {:?} is produced by no node", output.name))?;
        if k.rank != 2 {
            return Err(format!(
                "output {:?} has rank {}, expected 2",
                output.name, k.rank
            ));
        }
    }
    Ok(())
}

fn define<'a>(known: &mut HashMap<&'a str, Known>, name: &'a str, k: Known) -> Result<(), String> {
    if name.is_empty() {
        return Err("a tensor without a name".into());
    }
    if known.insert(name, k).is_some() {
        return Err(format!("tensor {name:?} is defined twice"));
    }
    Ok(())
}

/// An initializer's facts, after checking that its data is what its type
/// and dimensions say (tract would index or allocate by them).
fn initializer(t: &pb::TensorProto) -> Result<Known, String> {
    if t.data_location == Some(pb::tensor_proto::DataLocation::External as i32) {
        return Err("stored outside the file".into());
    }
    let mut count: i64 = 1;
    for &d in &t.dims {
        if d < 0 {
            return Err(format!("negative dimension {d}"));
        }
        count = count
            .checked_mul(d)
            .filter(|&c| c <= i64::from(u32::MAX))
            .ok_or("too many elements")?;
    }
    let count = count as usize;
    let dtype = DataType::try_from(t.data_type).map_err(|_| "unknown element type")?;
    let (size, typed) = match dtype {
        DataType::Float => (4, t.float_data.len()),
        DataType::Int64 => (8, t.int64_data.len()),
        DataType::Int8 | DataType::Uint8 => (1, t.int32_data.len()),
        other => return Err(format!("element type {}", other.as_str_name())),
    };
    let found = if t.raw_data.is_empty() {
        typed
    } else {
        if typed != 0 {
            return Err("data both raw and typed".into());
        }
        if !t.raw_data.len().is_multiple_of(size) {
            return Err(format!(
                "{} raw bytes for {size}-byte elements",
                t.raw_data.len()
            ));
        }
        t.raw_data.len() / size
    };
    if found != count {
        return Err(format!("{found} elements for dimensions {:?}", t.dims));
    }
    // The exporter writes finite weights only. An infinite one (a flipped
    // exponent bit) makes activations infinite, and tract's QuantizeLinear
    // adds its zero point to the saturated `i32` of an infinite product:
    // overflow (a panic with overflow checks, a wrapped value without).
    if dtype == DataType::Float {
        let finite = if t.raw_data.is_empty() {
            t.float_data.iter().all(|v| v.is_finite())
        } else {
            t.raw_data
                .chunks_exact(4)
                .all(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")).is_finite())
        };
        if !finite {
            return Err("a weight is NaN or infinite".into());
        }
    }
    let ints = (dtype == DataType::Int64 && count <= 64).then(|| {
        if t.raw_data.is_empty() {
            t.int64_data.clone()
        } else {
            t.raw_data
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")))
                .collect()
        }
    });
    Ok(Known {
        rank: t.dims.len(),
        single: t.dims.first() == Some(&1),
        dims: Some(t.dims.clone()),
        ints,
        ..Known::default()
    })
}

/// The `axis` of a node, given the rank it indexes (`default` if absent).
fn axis(node: &pb::NodeProto, default: i64, rank: usize) -> Result<usize, String> {
    let value = match node.attribute.iter().find(|a| a.name == "axis") {
        None => default,
        Some(a) if a.r#type == pb::attribute_proto::AttributeType::Int as i32 => a.i,
        Some(_) => return Err("attribute axis is not an integer".into()),
    };
    normalise(value, rank).ok_or_else(|| format!("axis {value} outside rank {rank}"))
}

/// `axis` (negative counts from the end) as an index below `rank`.
fn normalise(axis: i64, rank: usize) -> Option<usize> {
    let rank = rank as i64;
    let a = if axis < 0 { axis + rank } else { axis };
    (0..rank).contains(&a).then_some(a as usize)
}

/// A numpy-style broadcast: its rank, and its rows are `N` when some input
/// of full rank has `N` rows and every other one of full rank `N` or 1.
fn broadcast(inputs: &[&Known]) -> Known {
    let rank = inputs.iter().map(|k| k.rank).max().unwrap_or(0);
    let full: Vec<&&Known> = inputs.iter().filter(|k| k.rank == rank).collect();
    Known {
        rows: rank > 0 && full.iter().any(|k| k.rows) && full.iter().all(|k| k.rows || k.single),
        ..Known::of_rank(rank)
    }
}

/// `x`'s rows, for an operator that keeps its shape.
fn same_rows(x: &Known) -> Known {
    Known {
        rows: x.rows,
        single: x.single,
        ..Known::of_rank(x.rank)
    }
}

fn check_node(node: &pb::NodeProto, known: &HashMap<&str, Known>) -> Result<Known, String> {
    if !(node.domain.is_empty() || node.domain == "ai.onnx") {
        return Err(format!("domain {:?}", node.domain));
    }
    let Some(&(_, min_in, max_in)) = OPERATORS.iter().find(|o| o.0 == node.op_type) else {
        return Err(format!(
            "operator {:?} is not one the exporter writes",
            node.op_type
        ));
    };
    if !(min_in..=max_in).contains(&node.input.len()) {
        return Err(format!("{} inputs", node.input.len()));
    }
    if node.output.len() != 1 {
        return Err(format!("{} outputs, expected 1", node.output.len()));
    }
    let inputs: Vec<&Known> = node
        .input
        .iter()
        .map(|name| {
            known
                .get(name.as_str())
                .ok_or_else(|| format!("input {name:?} is defined by no earlier node"))
        })
        .collect::<Result<_, _>>()?;
    let rank = inputs[0].rank;
    Ok(match node.op_type.as_str() {
        "Add" | "Mul" | "Where" => broadcast(&inputs),
        "Cast" | "Relu" => same_rows(inputs[0]),
        "Identity" => inputs[0].clone(),
        "Softmax" | "LayerNormalization" => {
            axis(node, -1, rank)?;
            same_rows(inputs[0])
        }
        "DequantizeLinear" | "QuantizeLinear" => {
            if inputs[1].rank == 1 {
                axis(node, 1, rank)?;
            } else if inputs[1].rank > 1 {
                return Err("a scale of rank above 1".into());
            }
            same_rows(inputs[0])
        }
        "Gather" => gather(node, inputs[0], inputs[1])?,
        "Reshape" => reshape(inputs[0], inputs[1])?,
        "ReduceSum" => reduce_sum(node, inputs[0], inputs[1])?,
        "MatMul" | "MatMulInteger" => matmul(&inputs)?,
        "Concat" => concat(node, &inputs)?,
        _ => unreachable!("operators are matched above"),
    })
}

/// `Reshape` to a constant shape vector with at most one `-1`, copying no
/// dimension the input lacks.
fn reshape(x: &Known, shape: &Known) -> Result<Known, String> {
    let dims = shape.ints.as_ref().ok_or("the shape is not a constant")?;
    if shape.rank != 1 {
        return Err("the shape is not a vector".into());
    }
    if dims.iter().filter(|&&d| d == -1).count() > 1 || dims.iter().any(|&d| d < -1) {
        return Err(format!("shape {dims:?}"));
    }
    if dims.iter().enumerate().any(|(i, &d)| d == 0 && i >= x.rank) {
        return Err(format!("shape {dims:?} copies a dimension the input lacks"));
    }
    Ok(Known {
        single: dims.first() == Some(&1),
        row_ids: x.row_ids,
        ..Known::of_rank(dims.len())
    })
}

/// `MatMul` and `MatMulInteger`: no scalar operand, zero points of rank
/// at most 1.
fn matmul(inputs: &[&Known]) -> Result<Known, String> {
    let (a, b) = (inputs[0].rank, inputs[1].rank);
    if a == 0 || b == 0 {
        return Err("a scalar operand".into());
    }
    for zero_point in inputs.iter().skip(2) {
        if zero_point.rank > 1 {
            return Err("a zero point of rank above 1".into());
        }
    }
    let out = match (a, b) {
        (1, 1) => 0,
        (1, b) => b - 1,
        (a, 1) => a - 1,
        (a, b) => a.max(b),
    };
    Ok(Known {
        // `[N, k] · [k, m]` has the rows of its left operand.
        rows: a == 2 && b == 2 && inputs[0].rows,
        ..Known::of_rank(out)
    })
}

/// `Concat` of inputs of one rank along an explicit axis.
fn concat(node: &pb::NodeProto, inputs: &[&Known]) -> Result<Known, String> {
    let r = inputs[0].rank;
    if inputs.iter().any(|k| k.rank != r) {
        return Err("inputs of different ranks".into());
    }
    if !node.attribute.iter().any(|a| a.name == "axis") {
        return Err("no axis".into());
    }
    let a = axis(node, 0, r)?;
    Ok(Known {
        rows: a > 0 && inputs.iter().all(|k| k.rows),
        padded_rows: a == 0 && matches!(inputs, [rows, one] if rows.rows && one.single && r > 0),
        ..Known::of_rank(r)
    })
}

/// `ReduceSum` over constant axes, each within the rank, once; `keepdims`
/// 0 or 1. The rows stay `N` unless the sum is over them; a sum over
/// exactly the slots (axis 0) of a slot-major tensor, not kept, has rows
/// `N`.
fn reduce_sum(node: &pb::NodeProto, x: &Known, axes: &Known) -> Result<Known, String> {
    let axes = axes.ints.as_ref().ok_or("axes are not a constant")?;
    if axes.is_empty() {
        return Err("no axes".into());
    }
    let keep = match node.attribute.iter().find(|a| a.name == "keepdims") {
        None => true,
        Some(a) if a.r#type == pb::attribute_proto::AttributeType::Int as i32 => match a.i {
            0 => false,
            1 => true,
            other => return Err(format!("keepdims {other}")),
        },
        Some(_) => return Err("attribute keepdims is not an integer".into()),
    };
    if node
        .attribute
        .iter()
        .any(|a| a.name == "noop_with_empty_axes")
    {
        return Err("noop_with_empty_axes".into());
    }
    let mut seen = vec![false; x.rank];
    for &a in axes {
        let i = normalise(a, x.rank).ok_or_else(|| format!("axis {a} outside rank {}", x.rank))?;
        if std::mem::replace(&mut seen[i], true) {
            return Err(format!("axis {a} twice"));
        }
    }
    let rank = if keep { x.rank } else { x.rank - axes.len() };
    let over_slots = x.slot_major && !keep && axes.len() == 1 && seen[0];
    Ok(Known {
        rows: (x.rows && !seen[0]) || over_slots,
        ..Known::of_rank(rank)
    })
}

/// `Gather`: the axis within the data's rank and, where both are
/// constant, every index within the gathered dimension (tract folds a
/// constant `Gather` without a bounds check). Indices that are not
/// constant must be row ids, gathered along the rows of a tensor of `N`
/// rows, or padded row ids along those of `N + 1` rows: tract's `Gather`
/// does not check them when it runs either.
fn gather(node: &pb::NodeProto, data: &Known, indices: &Known) -> Result<Known, String> {
    if data.rank == 0 {
        return Err("gathers from a scalar".into());
    }
    let a = axis(node, 0, data.rank)?;
    let rank = data.rank + indices.rank - 1;
    match &indices.ints {
        Some(values) => {
            let len = data
                .dims
                .as_ref()
                .map(|d| d[a])
                .ok_or("constant indices into a dimension of unknown length")?;
            if let Some(bad) = values.iter().find(|&&i| !(-len..len).contains(&i)) {
                return Err(format!("index {bad} outside 0..{len}"));
            }
            Ok(Known {
                rows: a > 0 && data.rows,
                ..Known::of_rank(rank)
            })
        }
        None if indices.row_ids && a == 0 && data.rows => Ok(Known::of_rank(rank)),
        None if indices.padded_row_ids && a == 0 && data.padded_rows => Ok(Known {
            slot_major: indices.slot_major && indices.rank == 2,
            ..Known::of_rank(rank)
        }),
        None => Err(
            "indices that are not constant must be row ids (action_rows) into a tensor of N \
             rows, or padded row ids (incoming_sources) into one of N + 1 rows"
                .into(),
        ),
    }
}

#[cfg(test)]
mod tests {
    use prost::Message;

    use super::*;
    use crate::policy::{SHIPPED_MODELS, contract};

    fn shipped(name: &str) -> pb::ModelProto {
        let (_, bytes) = SHIPPED_MODELS.iter().find(|(n, _)| *n == name).unwrap();
        pb::ModelProto::decode(*bytes).unwrap()
    }

    fn nodes(m: &mut pb::ModelProto) -> &mut Vec<pb::NodeProto> {
        &mut m.graph.as_mut().unwrap().node
    }

    fn initializer_mut<'a>(m: &'a mut pb::ModelProto, name: &str) -> &'a mut pb::TensorProto {
        let g = m.graph.as_mut().unwrap();
        g.initializer.iter_mut().find(|t| t.name == name).unwrap()
    }

    /// The first node of operator `op`.
    fn first<'a>(m: &'a mut pb::ModelProto, op: &str) -> &'a mut pb::NodeProto {
        nodes(m).iter_mut().find(|n| n.op_type == op).unwrap()
    }

    /// Replaces the int64 constant named by input `k` of the first `op`.
    fn set_constant(m: &mut pb::ModelProto, op: &str, k: usize, values: &[i64]) {
        let name = first(m, op).input[k].clone();
        let t = initializer_mut(m, &name);
        t.dims = if t.dims.is_empty() {
            vec![]
        } else {
            vec![values.len() as i64]
        };
        t.raw_data.clear();
        t.int64_data = values.to_vec();
    }

    /// The zero row the first `Concat` appends to the node features.
    fn first_zero_row(m: &mut pb::ModelProto) -> String {
        let concat = nodes(m).iter().find(|n| n.op_type == "Concat").unwrap();
        concat.input[1].clone()
    }

    fn refused(m: &pb::ModelProto, expected: &str) {
        let e = check_graph(m).unwrap_err();
        assert!(e.contains(expected), "{e}");
    }

    #[test]
    fn the_shipped_actors_pass() {
        for (name, _) in SHIPPED_MODELS {
            check_graph(&shipped(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    /// The inputs that made tract 0.23.10 panic under `cargo fuzz`
    /// (fuzz/regressions/model_load/), rebuilt from a shipped actor.
    #[test]
    fn what_made_tract_panic_is_refused() {
        // A constant Gather index past its data: folded without a bounds
        // check (the fuzzer's was Gather(Shape(node_features), 11)).
        let mut m = shipped("magec-lean");
        let zero_row = first_zero_row(&mut m);
        m.graph.as_mut().unwrap().initializer.push(pb::TensorProto {
            name: "index11".into(),
            data_type: DataType::Int64 as i32,
            dims: vec![1],
            int64_data: vec![11],
            ..Default::default()
        });
        let g = nodes(&mut m)
            .iter_mut()
            .filter(|n| n.op_type == "Gather")
            .last()
            .unwrap();
        g.input = vec![zero_row, "index11".into()];
        refused(&m, "index 11 outside 0..1");
        // Format 1's operators (an Unsqueeze past the output's rank, a
        // Range of negative length made tract panic) are no longer read.
        for op in ["Unsqueeze", "Range", "Shape", "Equal"] {
            let mut m = shipped("magec-lean");
            nodes(&mut m)[1].op_type = op.into();
            refused(&m, &format!("{op:?} is not one the exporter writes"));
        }
        // A graph output no node produces: tract indexes a map by its name.
        let mut m = shipped("magec-lean");
        let out = m.graph.as_mut().unwrap().output.last_mut().unwrap();
        out.name.push('x');
        refused(&m, "is produced by no node");
        // A Gather of the action rows by themselves: indices that are row
        // ids, but into a tensor of G rows, not N; tract's Gather runs off
        // the end of it (an overflow, then a slice index out of bounds).
        let mut m = shipped("magec-lean-int8");
        let rows = contract::INPUTS[contract::ACTION_ROWS_INPUT];
        let g = nodes(&mut m)
            .iter_mut()
            .find(|n| n.op_type == "Reshape" && n.input[0] == rows)
            .unwrap()
            .output[0]
            .clone();
        let gather = nodes(&mut m)
            .iter_mut()
            .find(|n| n.op_type == "Gather" && n.input[1] == g)
            .unwrap();
        gather.input[0] = rows.into();
        refused(&m, "into a tensor of N rows");
    }

    /// `incoming_sources` holds padded row ids, up to `N` inclusive: only a
    /// tensor of `N` rows with exactly one row appended may be gathered by
    /// it, and only a sum over its slot axis gives node rows again.
    #[test]
    fn padded_row_ids_index_the_rows_and_one_more() {
        let sources = contract::INPUTS[contract::INCOMING_SOURCES_INPUT];
        let by_sources = |m: &mut pb::ModelProto| -> usize {
            nodes(m)
                .iter()
                .position(|n| n.op_type == "Gather" && n.input[1] == sources)
                .unwrap()
        };
        // Gathered from the node features themselves: index N is past them.
        let mut m = shipped("magec-lean");
        let k = by_sources(&mut m);
        nodes(&mut m)[k].input[0] = contract::INPUTS[contract::NODE_FEATURES_INPUT].into();
        refused(
            &m,
            "or padded row ids (incoming_sources) into one of N + 1 rows",
        );
        // Two rows appended instead of one: still refused (it would be safe,
        // but it is not what the exporter writes, and one row is what the
        // check can count).
        let mut m = shipped("magec-lean");
        let zero_row = first_zero_row(&mut m);
        let z = initializer_mut(&mut m, &zero_row);
        z.dims[0] = 2;
        z.raw_data = [z.raw_data.clone(), z.raw_data.clone()].concat();
        refused(
            &m,
            "or padded row ids (incoming_sources) into one of N + 1 rows",
        );
        // A sum over the wrong axis, or keeping it, leaves no node rows for
        // the action rows.
        let mut m = shipped("magec-lean-int8");
        set_constant(&mut m, "ReduceSum", 1, &[1]);
        refused(&m, "into a tensor of N rows");
        // Over more axes, or with the slot axis kept, the rank is wrong.
        let mut m = shipped("magec-lean-int8");
        set_constant(&mut m, "ReduceSum", 1, &[0, 1]);
        refused(&m, "inputs of different ranks");
        let mut m = shipped("magec-lean-int8");
        let sum = first(&mut m, "ReduceSum");
        sum.attribute.retain(|a| a.name != "keepdims");
        refused(&m, "inputs of different ranks");
        let mut m = shipped("magec-lean-int8");
        set_constant(&mut m, "ReduceSum", 1, &[3]);
        refused(&m, "axis 3 outside rank 3");
        let mut m = shipped("magec-lean");
        let sum = first(&mut m, "ReduceSum");
        sum.input[1] = sources.into();
        refused(&m, "axes are not a constant");
    }

    #[test]
    fn structure_is_checked() {
        let mut m = shipped("magec-lean-int8");
        nodes(&mut m)[3].op_type = "Loop".into();
        refused(&m, "\"Loop\" is not one the exporter writes");
        let mut m = shipped("magec-lean");
        nodes(&mut m)[5].input.pop();
        refused(&m, "1 inputs");
        let mut m = shipped("magec-lean");
        let late = nodes(&mut m).last().unwrap().output[0].clone();
        nodes(&mut m)[2].input[0] = late;
        refused(&m, "defined by no earlier node");
        let mut m = shipped("magec-lean");
        let first = nodes(&mut m)[0].output[0].clone();
        nodes(&mut m)[1].output[0] = first;
        refused(&m, "defined twice");
        let mut m = shipped("magec-lean");
        m.opset_import[0].version = 11;
        refused(&m, "opset 11");
        let mut m = shipped("magec-lean");
        set_constant(&mut m, "Reshape", 1, &[-1, -1]);
        refused(&m, "shape [-1, -1]");
    }

    #[test]
    fn weights_match_their_dimensions() {
        let mut m = shipped("magec-lean");
        // The first product on a weight.
        let g = m.graph.as_ref().unwrap();
        let name = g
            .node
            .iter()
            .filter(|n| n.op_type == "MatMul")
            .map(|n| n.input[1].clone())
            .find(|w| g.initializer.iter().any(|t| t.name == *w))
            .unwrap();
        let w = initializer_mut(&mut m, &name);
        let dims = w.dims.clone();
        w.dims[0] += 1;
        refused(&m, "elements for dimensions");
        let w = initializer_mut(&mut m, &name);
        w.dims[0] = -1;
        refused(&m, "negative dimension");
        let w = initializer_mut(&mut m, &name);
        w.dims = vec![1 << 40, 1 << 40];
        refused(&m, "too many elements");
        let w = initializer_mut(&mut m, &name);
        w.dims = dims;
        w.data_type = DataType::Bfloat16 as i32;
        refused(&m, "element type BFLOAT16");
        // An infinite LayerNorm gain (fuzz/regressions/model_load/).
        let w = initializer_mut(&mut m, &name);
        w.data_type = DataType::Float as i32;
        w.raw_data[4..8].copy_from_slice(&f32::INFINITY.to_le_bytes());
        refused(&m, "NaN or infinite");
    }

    #[test]
    fn ranks_and_axes() {
        assert_eq!(normalise(-1, 2), Some(1));
        assert_eq!(normalise(2, 2), None);
        assert_eq!(normalise(-3, 2), None);
        assert_eq!(normalise(i64::MIN, 2), None);
        assert_eq!(normalise(0, 0), None);
    }
}
