//! What one int8 product costs in tract against f32, at the actor's own
//! shapes, and where inside tract's plan that cost goes: the question
//! behind the int8 file's layout (`export`: which products compute in int8,
//! which only store int8 weights) and behind the speed target of an int8
//! actor faster than f32.
//!
//! Each formulation is a one-product ONNX graph written with the exporter's
//! own graph writer and weight quantiser (`export::onnx::Graph`,
//! `export::quantise::per_column`), loaded and optimised by tract as the
//! runtime does, and run on one thread:
//!
//! - `f32`: `MatMul` with f32 weights;
//! - `f32 on int8 weights`: `MatMul` on `DequantizeLinear` of per-column
//!   int8 weights (what the file does before the scores; tract folds the
//!   dequantisation at load);
//! - `u8 · i8, as exported`: `QuantizeLinear` to uint8 with a calibrated
//!   scale and zero point, `MatMulInteger` with it, `Cast`, per-column
//!   rescale as a `[1, n]` row (what the file does after the scores);
//! - `u8 · i8, [n] rescale`: the same with the rescale as a vector (what
//!   the file did until 2026-12-24);
//! - `u8 · i8, cast quantise`: the activation to uint8 as `x / s + z + ½`
//!   cast to uint8 (a vectorised `Mul`+`Add` and a saturating `Cast`
//!   instead of `QuantizeLinear`), `[1, n]` rescale;
//! - `u8 · i8, per-tensor w`: as the cast quantise, with one weight scale
//!   for the whole matrix, so the rescale is one number;
//! - `i8 · i8, symmetric`: int8 activations, zero point 0 (`QuantizeLinear`),
//!   `MatMulInteger` without zero points;
//! - `QLinearMatMul`: uint8 in and out, then `DequantizeLinear`.
//!
//! For each: the median and p99 of single runs, the relative error against
//! the f32 product, the matrix kernel tract chose, and the median of each
//! node of tract's plan over separate profiled runs.
//!
//! ```sh
//! cargo bench -p model_export --bench int8_products
//! ```
//!
//! A timed binary rather than criterion: the figures wanted are a table of
//! formulations side by side, each a distribution of single runs.

use std::time::{Duration, Instant};

use model_export::export::ActivationRange;
use model_export::export::onnx::{Attr, Dim, Graph};
use model_export::export::quantise::per_column;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tract_onnx::pb::tensor_proto::DataType;
use tract_onnx::prelude::*;

/// The actor's product shapes (`[m, k] · [k, n]`) on Cumberland: the
/// selector's inner blocks on the pooled vector, the selector's first block
/// over the 15 slots, a message-passing layer over 47 plan rows.
const SHAPES: [(&str, usize, usize, usize); 3] = [
    ("selector inner", 1, 64, 64),
    ("selector over slots", 15, 64, 64),
    ("message passing", 47, 32, 32),
];
const WARM_UP: usize = 1_000;
const TIMED: usize = 20_000;
const PROFILED: usize = 5_000;

#[derive(Clone, Copy)]
enum Form {
    F32,
    F32OnInt8Weights,
    U8Exported,
    U8VectorRescale,
    U8CastQuantise,
    U8PerTensorWeights,
    I8Symmetric,
    QLinear,
}

impl Form {
    const ALL: [Form; 8] = [
        Form::F32,
        Form::F32OnInt8Weights,
        Form::U8Exported,
        Form::U8VectorRescale,
        Form::U8CastQuantise,
        Form::U8PerTensorWeights,
        Form::I8Symmetric,
        Form::QLinear,
    ];

    fn name(self) -> &'static str {
        match self {
            Form::F32 => "f32",
            Form::F32OnInt8Weights => "f32 on int8 weights",
            Form::U8Exported => "u8 · i8, as exported",
            Form::U8VectorRescale => "u8 · i8, [n] rescale",
            Form::U8CastQuantise => "u8 · i8, cast quantise",
            Form::U8PerTensorWeights => "u8 · i8, per-tensor w",
            Form::I8Symmetric => "i8 · i8, symmetric",
            Form::QLinear => "QLinearMatMul",
        }
    }
}

/// One product's operands: activations `[m, k]` in the calibrated range,
/// weights `[k, n]`.
struct Operands {
    m: usize,
    k: usize,
    n: usize,
    x: Vec<f32>,
    w: Vec<f32>,
    range: ActivationRange,
}

impl Operands {
    fn draw(m: usize, k: usize, n: usize, rng: &mut ChaCha8Rng) -> Operands {
        // A layer's input after ReLU and a LayerNorm-like spread: mostly
        // positive, some negative.
        let x: Vec<f32> = (0..m * k).map(|_| rng.random_range(-0.5..2.0)).collect();
        let w: Vec<f32> = (0..k * n)
            .map(|_| rng.random_range(-1.0..1.0) / (k as f32).sqrt())
            .collect();
        let lo = x.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        Operands {
            m,
            k,
            n,
            x,
            w,
            range: ActivationRange { lo, hi },
        }
    }

    /// `x · w` in f64 (the reference of the error column).
    fn exact(&self) -> Vec<f64> {
        let mut y = vec![0.0; self.m * self.n];
        for i in 0..self.m {
            for j in 0..self.n {
                y[i * self.n + j] = (0..self.k)
                    .map(|l| f64::from(self.x[i * self.k + l]) * f64::from(self.w[l * self.n + j]))
                    .sum();
            }
        }
        y
    }
}

/// Symmetric int8 of a whole matrix with one scale (±127).
fn per_tensor(weight: &[f32]) -> (Vec<i8>, f32) {
    let m = weight.iter().fold(0.0f32, |a, b| a.max(b.abs()));
    let scale = if m > 0.0 { m / 127.0 } else { 1.0 };
    let values = weight
        .iter()
        .map(|w| (w / scale).round().clamp(-127.0, 127.0) as i8)
        .collect();
    (values, scale)
}

/// The one-product graph of `form` on `op`'s weights.
fn graph(form: Form, op: &Operands) -> tract_onnx::pb::ModelProto {
    let (m, k, n) = (op.m, op.k, op.n);
    let mut g = Graph::default();
    let x = g.input("x", DataType::Float, &[Dim::Fixed(m), Dim::Fixed(k)]);
    let q = per_column(&op.w, k, n);
    let float = Attr::Int("to", DataType::Float as i64);
    let y = match form {
        Form::F32 => {
            let w = g.f32s("weight", &[k, n], &op.w);
            g.op("MatMul", &[&x, &w], &[])
        }
        Form::F32OnInt8Weights => {
            let wq = g.i8s("weight_q", &[k, n], &q.values);
            let s = g.f32s("w_scale", &[n], &q.scales);
            let w = g.op("DequantizeLinear", &[&wq, &s], &[Attr::Int("axis", 1)]);
            g.op("MatMul", &[&x, &w], &[])
        }
        Form::U8CastQuantise | Form::U8PerTensorWeights => {
            let (scale, zero) = op.range.uint8_params();
            let inv = g.f32s("x_inv_scale", &[], &[1.0 / scale]);
            let offset = g.f32s("x_zero_half", &[], &[f32::from(zero) + 0.5]);
            let scaled = g.op("Mul", &[&x, &inv], &[]);
            let shifted = g.op("Add", &[&scaled, &offset], &[]);
            let uint8 = Attr::Int("to", DataType::Uint8 as i64);
            let xq = g.op("Cast", &[&shifted], &[uint8]);
            let zp = g.u8s("x_zero", &[], &[zero]);
            let (values, rescale, dims) = match form {
                Form::U8CastQuantise => {
                    let r = q.scales.iter().map(|s| s * scale).collect();
                    (q.values.clone(), r, vec![1, n])
                }
                _ => {
                    let (values, w_scale) = per_tensor(&op.w);
                    (values, vec![w_scale * scale], vec![])
                }
            };
            let wq = g.i8s("weight_q", &[k, n], &values);
            let acc = g.op("MatMulInteger", &[&xq, &wq, &zp], &[]);
            let acc = g.op("Cast", &[&acc], &[float]);
            let rescale = g.f32s("rescale", &dims, &rescale);
            g.op("Mul", &[&acc, &rescale], &[])
        }
        Form::U8Exported | Form::U8VectorRescale | Form::I8Symmetric => {
            let (scale, xq, zero) = match form {
                Form::U8Exported | Form::U8VectorRescale => {
                    let (scale, zero) = op.range.uint8_params();
                    let s = g.f32s("x_scale", &[], &[scale]);
                    let zp = g.u8s("x_zero", &[], &[zero]);
                    (scale, g.op("QuantizeLinear", &[&x, &s, &zp], &[]), Some(zp))
                }
                _ => {
                    let scale = op.range.lo.abs().max(op.range.hi.abs()) / 127.0;
                    let s = g.f32s("x_scale", &[], &[scale]);
                    let zp = g.i8s("x_zero", &[], &[0]);
                    (scale, g.op("QuantizeLinear", &[&x, &s, &zp], &[]), None)
                }
            };
            let wq = g.i8s("weight_q", &[k, n], &q.values);
            let acc = match &zero {
                Some(zp) => g.op("MatMulInteger", &[&xq, &wq, zp], &[]),
                None => g.op("MatMulInteger", &[&xq, &wq], &[]),
            };
            let acc = g.op("Cast", &[&acc], &[float]);
            let rescale: Vec<f32> = q.scales.iter().map(|s| s * scale).collect();
            let dims = match form {
                Form::U8Exported => vec![1, n],
                _ => vec![n],
            };
            let rescale = g.f32s("rescale", &dims, &rescale);
            g.op("Mul", &[&acc, &rescale], &[])
        }
        Form::QLinear => {
            let (x_scale, x_zero) = op.range.uint8_params();
            // The output's range from the exact product.
            let exact = op.exact();
            let lo = exact.iter().copied().fold(f64::INFINITY, f64::min) as f32;
            let hi = exact.iter().copied().fold(f64::NEG_INFINITY, f64::max) as f32;
            let (y_scale, y_zero) = ActivationRange { lo, hi }.uint8_params();
            let xs = g.f32s("x_scale", &[], &[x_scale]);
            let xz = g.u8s("x_zero", &[], &[x_zero]);
            let xq = g.op("QuantizeLinear", &[&x, &xs, &xz], &[]);
            let wq = g.i8s("weight_q", &[k, n], &q.values);
            let ws = g.f32s("w_scale", &[n], &q.scales);
            let wz = g.i8s("w_zero", &[n], &vec![0; n]);
            let ys = g.f32s("y_scale", &[], &[y_scale]);
            let yz = g.u8s("y_zero", &[], &[y_zero]);
            let yq = g.op(
                "QLinearMatMul",
                &[&xq, &xs, &xz, &wq, &ws, &wz, &ys, &yz],
                &[],
            );
            g.op("DequantizeLinear", &[&yq, &ys, &yz], &[])
        }
    };
    g.output(&y, "y", DataType::Float, &[Dim::Fixed(m), Dim::Fixed(n)]);
    g.into_model("int8_products", &[])
}

/// What one formulation measured.
struct Measured {
    median: Duration,
    p99: Duration,
    /// max |y - exact| / max |exact|.
    error: f64,
    /// tract's matrix kernels in the plan.
    kernels: Vec<String>,
    /// Each plan node (operator, name) with its median over profiled runs.
    nodes: Vec<(String, String, Duration)>,
}

fn measure(form: Form, op: &Operands) -> TractResult<Measured> {
    let plan = tract_onnx::onnx()
        .model_for_proto_model(&graph(form, op))?
        .into_optimized()?
        .into_runnable()?;
    let kernels = plan
        .model()
        .nodes()
        .iter()
        .filter(|node| node.op().name() == "OptMatMul")
        .filter_map(|node| {
            let info = node.op().info().ok()?.join(" ");
            let start = info.find("with [")? + "with [".len();
            let end = info[start..].find(']')? + start;
            Some(info[start..end].to_string())
        })
        .collect();
    let x = tract_ndarray::Array2::from_shape_vec((op.m, op.k), op.x.clone())?.into_tensor();
    let mut state = TypedSimpleState::new(&plan)?;
    let mut run = || state.run(tvec![x.clone().into_tvalue()]);
    let y = run()?;
    let y = y[0].try_as_plain_ram()?;
    let y = y.as_slice::<f32>()?;
    let exact = op.exact();
    let scale = exact.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    let error = y
        .iter()
        .zip(&exact)
        .map(|(a, b)| (f64::from(*a) - b).abs())
        .fold(0.0, f64::max)
        / scale;
    for _ in 0..WARM_UP {
        run()?;
    }
    let mut times: Vec<Duration> = (0..TIMED)
        .map(|_| {
            let t = Instant::now();
            let r = run();
            let elapsed = t.elapsed();
            r.map(|_| elapsed)
        })
        .collect::<TractResult<_>>()?;
    times.sort();
    // Each node timed around tract's own `eval`, in runs of their own (the
    // clock around every node slows the run it is in).
    let mut per_node: Vec<Vec<Duration>> = vec![Vec::new(); plan.model().nodes().len()];
    for _ in 0..PROFILED {
        state.set_input(0, x.clone().into_tvalue())?;
        state.exec_plan_with_eval(|ctx, st, node, inputs| {
            let t = Instant::now();
            let out = tract_onnx::tract_core::plan::eval(ctx, st, node, inputs);
            per_node[node.id].push(t.elapsed());
            out
        })?;
    }
    let nodes = plan
        .model()
        .nodes()
        .iter()
        .zip(per_node)
        .filter(|(_, t)| !t.is_empty())
        .map(|(node, mut t)| {
            t.sort();
            (
                node.op().name().to_string(),
                node.name.clone(),
                t[t.len() / 2],
            )
        })
        .collect();
    Ok(Measured {
        median: times[TIMED / 2],
        p99: times[TIMED * 99 / 100],
        error,
        kernels,
        nodes,
    })
}

fn cpu() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

fn main() -> TractResult<()> {
    // Seeded: the same operands on every run and machine.
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    println!(
        "int8 products in tract, {} ({}); median and p99 of {TIMED} single runs after {WARM_UP}; each plan node's median over {PROFILED} profiled runs",
        cpu(),
        std::env::consts::ARCH,
    );
    for (what, m, k, n) in SHAPES {
        let op = Operands::draw(m, k, n, &mut rng);
        println!(
            "[{m}, {k}] · [{k}, {n}] ({what}), {} multiply-adds",
            m * k * n
        );
        let mut f32_median = None;
        for form in Form::ALL {
            let r = measure(form, &op)?;
            let base = *f32_median.get_or_insert(r.median);
            println!(
                "  {:<22} median {:>7.2} µs ({:>4.2} × f32), p99 {:>7.2} µs, error {:.2e}, kernels {}",
                form.name(),
                r.median.as_secs_f64() * 1e6,
                r.median.as_secs_f64() / base.as_secs_f64(),
                r.p99.as_secs_f64() * 1e6,
                r.error,
                r.kernels.join(", "),
            );
            for (op, name, t) in &r.nodes {
                println!("      {:>7.2} µs  {op} ({name})", t.as_secs_f64() * 1e6);
            }
        }
    }
    Ok(())
}
