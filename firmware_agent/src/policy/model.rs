//! Loading an exported actor: read the file, check its metadata and its
//! inputs against [`contract`] and its graph ([`check`]: the operators the
//! exporter writes, with every name, axis and constant index tract would
//! trust), then let tract build a plan for this map's padded sizes once.
//! Everything a file can get wrong ends in a [`PolicyError`]; tract's loader
//! is also called behind `catch_unwind`, so that a malformed graph the check
//! lets through and that makes tract panic is an error too, where panics
//! unwind.
//!
//! It owns the loaded plan and what the file says about itself; it must not run
//! the actor or build observations: `Policy` runs the plan for one robot, and
//! `observation` builds its input.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use prost::Message;
use tract_onnx::pb;
use tract_onnx::prelude::*;

use super::{Capacity, PolicyError};
use super::{check, contract};
use crate::map::MAX_DEGREE;
use crate::observation::{EDGE_FEATURES, NODE_FEATURES, OBSERVATION_VERSION};

/// Largest model file read. The shipped actors are well under 1 MB; this
/// only stops a wrong path (a disk image, a log) from being read whole.
pub const MAX_MODEL_BYTES: u64 = 64 << 20;

/// Numeric precision of the actor's large matrix products.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    F32,
    /// int8 weights and activations, int32 accumulation (`MatMulInteger`).
    Int8,
}

/// What the file says about itself (its `magec.*` metadata).
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    pub observation_version: u32,
    pub precision: Precision,
    /// `lean`, `paper` or `custom`.
    pub preset: String,
    /// The actor's sizes, JSON.
    pub actor: String,
    pub checkpoint_sha256: String,
    pub training_command: String,
    /// int8 only: the calibration set's description.
    pub calibration: Option<String>,
    /// Size of the file, bytes.
    pub file_bytes: usize,
}

/// A loaded, optimised actor for one padded size; shared (`Arc`) by every
/// [`Policy`](super::Policy) that runs it.
#[derive(Debug)]
pub struct Model {
    pub(super) plan: Arc<TypedSimplePlan>,
    info: ModelInfo,
    capacity: Capacity,
    load_time: Duration,
}

impl Model {
    /// Reads and optimises the actor in `path` for `capacity`.
    pub fn load(path: &Path, capacity: Capacity) -> Result<Model, PolicyError> {
        let origin = path.display().to_string();
        let io = |source| PolicyError::Io {
            path: origin.clone(),
            source,
        };
        let size = std::fs::metadata(path).map_err(io)?.len();
        if size > MAX_MODEL_BYTES {
            return Err(PolicyError::Decode {
                origin,
                problem: format!("{size} bytes is more than the {MAX_MODEL_BYTES} accepted"),
            });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        Model::from_bytes(&bytes, &origin, capacity)
    }

    /// As [`load`](Model::load), from the file's bytes; `origin` names them
    /// in errors.
    pub fn from_bytes(
        bytes: &[u8],
        origin: &str,
        capacity: Capacity,
    ) -> Result<Model, PolicyError> {
        let start = Instant::now();
        let origin_s = origin.to_string();
        let proto = pb::ModelProto::decode(bytes).map_err(|e| PolicyError::Decode {
            origin: origin_s.clone(),
            problem: format!("not an ONNX protobuf: {e}"),
        })?;
        let info = read_info(&proto, origin, bytes.len())?;
        check_interface(&proto, origin)?;
        check::check_graph(&proto).map_err(|problem| PolicyError::Graph {
            origin: origin_s.clone(),
            problem,
        })?;
        let plan = catch_unwind(AssertUnwindSafe(|| optimise(&proto, capacity)))
            .map_err(|panic| PolicyError::Graph {
                origin: origin_s.clone(),
                problem: format!("tract panicked: {}", panic_message(&panic)),
            })?
            .map_err(|e| PolicyError::Graph {
                origin: origin_s,
                problem: format!("{e:#}"),
            })?;
        Ok(Model {
            plan,
            info,
            capacity,
            load_time: start.elapsed(),
        })
    }

    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The padded sizes the plan was built for.
    pub fn capacity(&self) -> Capacity {
        self.capacity
    }

    /// Time spent in [`from_bytes`](Model::from_bytes): decode, checks,
    /// tract's typing, optimisation and planning.
    pub fn load_time(&self) -> Duration {
        self.load_time
    }
}

pub(super) fn panic_message(panic: &Box<dyn std::any::Any + Send>) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_string())
}

/// Reads the `magec.*` metadata and refuses a file built for another
/// contract.
fn read_info(
    proto: &pb::ModelProto,
    origin: &str,
    file_bytes: usize,
) -> Result<ModelInfo, PolicyError> {
    let get = |key: &'static str| -> Result<&str, PolicyError> {
        proto
            .metadata_props
            .iter()
            .find(|p| p.key == key)
            .map(|p| p.value.as_str())
            .ok_or(PolicyError::Metadata {
                origin: origin.to_string(),
                key,
                problem: "missing".to_string(),
            })
    };
    let number = |key: &'static str| -> Result<u32, PolicyError> {
        let v = get(key)?;
        v.parse().map_err(|_| PolicyError::Metadata {
            origin: origin.to_string(),
            key,
            problem: format!("{v:?} is not a number"),
        })
    };
    let format = get(contract::KEY_FORMAT)?;
    if format != contract::FORMAT_ACTOR {
        return Err(PolicyError::Metadata {
            origin: origin.to_string(),
            key: contract::KEY_FORMAT,
            problem: format!(
                "{format:?}, expected {:?} (a file of another actor contract: re-export it from \
                 its checkpoint with this build's model-export)",
                contract::FORMAT_ACTOR
            ),
        });
    }
    let observation_version = number(contract::KEY_OBSERVATION_VERSION)?;
    if observation_version != OBSERVATION_VERSION {
        return Err(PolicyError::ObservationVersion {
            origin: origin.to_string(),
            found: observation_version,
            expected: OBSERVATION_VERSION,
        });
    }
    for (key, expected) in [
        (contract::KEY_MAX_DEGREE, MAX_DEGREE),
        (contract::KEY_NODE_FEATURES, NODE_FEATURES),
        (contract::KEY_EDGE_FEATURES, EDGE_FEATURES),
    ] {
        let found = number(key)? as usize;
        if found != expected {
            return Err(PolicyError::Metadata {
                origin: origin.to_string(),
                key,
                problem: format!("{found}, this build expects {expected}"),
            });
        }
    }
    let precision = match get(contract::KEY_PRECISION)? {
        contract::PRECISION_F32 => Precision::F32,
        contract::PRECISION_INT8 => Precision::Int8,
        other => {
            return Err(PolicyError::Metadata {
                origin: origin.to_string(),
                key: contract::KEY_PRECISION,
                problem: format!("{other:?} is neither f32 nor int8"),
            });
        }
    };
    Ok(ModelInfo {
        observation_version,
        precision,
        preset: get(contract::KEY_PRESET)?.to_string(),
        actor: get(contract::KEY_ACTOR)?.to_string(),
        checkpoint_sha256: get(contract::KEY_CHECKPOINT_SHA256)?.to_string(),
        training_command: get(contract::KEY_TRAINING_COMMAND)?.to_string(),
        calibration: get(contract::KEY_CALIBRATION).ok().map(str::to_string),
        file_bytes,
    })
}

/// Element type and rank of each input of [`contract::INPUTS`].
const INPUT_TYPES: [(pb::tensor_proto::DataType, usize); 5] = [
    (pb::tensor_proto::DataType::Float, 2),
    (pb::tensor_proto::DataType::Float, 2),
    (pb::tensor_proto::DataType::Int64, 2),
    (pb::tensor_proto::DataType::Int64, 2),
    (pb::tensor_proto::DataType::Bool, 2),
];

/// The graph's inputs and outputs are the contract's, by name, type and
/// rank, and its weights are inside the file.
fn check_interface(proto: &pb::ModelProto, origin: &str) -> Result<(), PolicyError> {
    let bad = |problem: String| PolicyError::Graph {
        origin: origin.to_string(),
        problem,
    };
    let graph = proto.graph.as_ref().ok_or_else(|| bad("no graph".into()))?;
    let initializers: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let inputs: Vec<&pb::ValueInfoProto> = graph
        .input
        .iter()
        .filter(|i| !initializers.contains(&i.name.as_str()))
        .collect();
    if inputs.len() != contract::INPUTS.len() {
        return Err(bad(format!(
            "{} inputs, expected {} ({})",
            inputs.len(),
            contract::INPUTS.len(),
            contract::INPUTS.join(", ")
        )));
    }
    for (k, (input, (name, (dtype, rank)))) in inputs
        .iter()
        .zip(contract::INPUTS.iter().zip(INPUT_TYPES))
        .enumerate()
    {
        if input.name != *name {
            return Err(bad(format!(
                "input {k} is {:?}, expected {name:?}",
                input.name
            )));
        }
        let tensor = match input.r#type.as_ref().and_then(|t| t.value.as_ref()) {
            Some(pb::type_proto::Value::TensorType(t)) => t,
            None => return Err(bad(format!("input {name:?} has no tensor type"))),
        };
        if tensor.elem_type != dtype as i32 {
            return Err(bad(format!(
                "input {name:?} has element type {}, expected {}",
                tensor.elem_type,
                dtype.as_str_name()
            )));
        }
        let found = tensor.shape.as_ref().map(|s| s.dim.len());
        if found != Some(rank) {
            return Err(bad(format!(
                "input {name:?} has rank {found:?}, expected {rank}"
            )));
        }
    }
    let outputs: Vec<&str> = graph.output.iter().map(|o| o.name.as_str()).collect();
    if outputs != contract::OUTPUTS {
        return Err(bad(format!(
            "outputs {outputs:?}, expected {:?}",
            contract::OUTPUTS
        )));
    }
    if let Some(t) = graph
        .initializer
        .iter()
        .find(|t| t.data_location == Some(pb::tensor_proto::DataLocation::External as i32))
    {
        return Err(bad(format!(
            "weight {:?} is stored outside the file; an actor file must be self-contained",
            t.name
        )));
    }
    Ok(())
}

/// tract: bind the inputs to the padded sizes, type, optimise, plan; the
/// file read with this crate's operators only ([`operators`](super::operators)).
fn optimise(proto: &pb::ModelProto, capacity: Capacity) -> TractResult<Arc<TypedSimplePlan>> {
    optimise_with(&super::operators::framework(), proto, capacity)
}

/// [`optimise`] with the operators of `framework`.
fn optimise_with(
    framework: &tract_onnx::Onnx,
    proto: &pb::ModelProto,
    capacity: Capacity,
) -> TractResult<Arc<TypedSimplePlan>> {
    let (n, s) = (capacity.nodes, capacity.slots);
    let mut model = framework.model_for_proto_model(proto)?;
    let facts = [
        f32::fact([n, NODE_FEATURES]),
        f32::fact([n, EDGE_FEATURES]),
        i64::fact([s, n]),
        i64::fact([1, MAX_DEGREE]),
        bool::fact([1, MAX_DEGREE]),
    ];
    for (k, fact) in facts.into_iter().enumerate() {
        model = model.with_input_fact(k, fact.into())?;
    }
    let typed = model.into_optimized()?;
    let plan = typed.into_runnable()?;
    let outputs = plan.model().output_outlets()?.len();
    if outputs != contract::OUTPUTS.len() {
        return Err(TractError::msg(format!(
            "the optimised plan has {outputs} outputs"
        )));
    }
    Ok(plan)
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::policy::SHIPPED_MODELS;

    /// A random input within the contract: any features, sources in
    /// `0..=N` (`N` the zero row), action rows in `0..N`, one valid slot at
    /// least.
    fn random_inputs(rng: &mut ChaCha8Rng, capacity: Capacity) -> TVec<TValue> {
        let (n, s) = (capacity.nodes, capacity.slots);
        let floats = |rng: &mut ChaCha8Rng, len: usize| -> Vec<f32> {
            (0..len).map(|_| rng.random_range(-1.0..2.0)).collect()
        };
        let nf = floats(rng, n * NODE_FEATURES);
        let tf = floats(rng, n * EDGE_FEATURES);
        let sources: Vec<i64> = (0..s * n).map(|_| rng.random_range(0..=n as i64)).collect();
        let rows: Vec<i64> = (0..MAX_DEGREE)
            .map(|_| rng.random_range(0..n as i64))
            .collect();
        let mut mask: Vec<bool> = (0..MAX_DEGREE).map(|_| rng.random_bool(0.5)).collect();
        mask[0] = true;
        tvec![
            Tensor::from_shape(&[n, NODE_FEATURES], &nf).unwrap().into(),
            Tensor::from_shape(&[n, EDGE_FEATURES], &tf).unwrap().into(),
            Tensor::from_shape(&[s, n], &sources).unwrap().into(),
            Tensor::from_shape(&[1, MAX_DEGREE], &rows).unwrap().into(),
            Tensor::from_shape(&[1, MAX_DEGREE], &mask).unwrap().into(),
        ]
    }

    /// The shipped actors read with this crate's operators plan the same
    /// nodes as with every tract-onnx operator, and compute the same bits.
    #[test]
    fn the_register_plans_what_tract_onnx_plans() {
        let capacity = Capacity {
            nodes: 47,
            slots: 10,
        };
        for (name, bytes) in SHIPPED_MODELS {
            let proto = pb::ModelProto::decode(*bytes).unwrap();
            let ours = optimise(&proto, capacity).unwrap();
            let full = optimise_with(&tract_onnx::onnx(), &proto, capacity).unwrap();
            let ops = |plan: &TypedSimplePlan| -> Vec<String> {
                plan.model()
                    .nodes()
                    .iter()
                    .map(|n| format!("{} {}", n.name, n.op().name()))
                    .collect()
            };
            assert_eq!(ops(&ours), ops(&full), "{name}: the plans differ");
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            for k in 0..50 {
                let inputs = random_inputs(&mut rng, capacity);
                let a = ours.run(inputs.clone()).unwrap();
                let b = full.run(inputs).unwrap();
                for (x, y) in a.iter().zip(&b) {
                    let bits = |t: &TValue| -> Vec<u32> {
                        let view = t.try_as_plain_ram().unwrap();
                        view.as_slice::<f32>()
                            .unwrap()
                            .iter()
                            .map(|v| v.to_bits())
                            .collect()
                    };
                    assert_eq!(bits(x), bits(y), "{name}, input {k}: the outputs differ");
                }
            }
        }
    }
}
