//! The ONNX operators an actor file may use, each registered with tract by
//! hand. `tract_onnx::onnx()` registers every ONNX operator tract knows
//! (recurrent layers, FFTs, tree ensembles, resizing, …); their builders sit
//! in one table, so the linker keeps all of them and the code they reach:
//! about 1.2 MB of the onboard aarch64 binary. This register holds only the
//! operators the exporter writes, which are also exactly the ones the graph
//! check accepts (`check::OPERATORS`; a test holds the two lists equal).
//!
//! Each builder makes what tract-onnx 0.23.10's own builder makes for the
//! attributes and inputs the check lets through (the same tract operators,
//! wired the same way), so the optimised plan is the same and the decisions
//! are bit for bit the same (`the_register_plans_what_tract_onnx_plans`).
//! Ten of them are one line on tract-hir's public operators. Five of
//! tract-onnx's builders make operators private to that crate (the opset-13
//! `ReduceSum` with its axes as an input, `LayerNormalization`,
//! `QuantizeLinear`, `DequantizeLinear`, `MatMulInteger`); here they are
//! written again for what the exporter writes, from tract-core's public
//! operators, and any other variant (a per-axis `QuantizeLinear`, a stash
//! type other than f32, blocked quantisation) is an error that names the
//! node. The number of inputs and outputs of each is the check's
//! (`check::OPERATORS`, one output each), which runs first; the builders
//! do not count them again (each operator's inference rules still do).
//!
//! It must not check the graph (`check` does) or plan it (`model` does).

use tract_onnx::model::{OnnxOpRegister, ParsingContext};
use tract_onnx::pb::NodeProto;
use tract_onnx::tract_core::ops::cast::cast;
use tract_onnx::tract_core::ops::einsum::EinSum;
use tract_onnx::tract_core::ops::math::{add, div, mul, rsqrt, square, sub};
use tract_onnx::tract_core::ops::nn::{Reduce, Reducer};
use tract_onnx::tract_core::ops::quant::{DequantizeLinearF32, quantize_linear_u8};
use tract_onnx::tract_hir::internal::*;
use tract_onnx::tract_hir::ops as hir;

/// What a builder returns: the operator, and no extra inputs.
type Built = TractResult<(Box<dyn InferenceOp>, Vec<String>)>;

/// The framework that reads actor files: tract-onnx's parser with this
/// module's operators only.
pub(super) fn framework() -> tract_onnx::Onnx {
    let mut reg = OnnxOpRegister::default();
    reg.insert("Add", |_, _| Ok((hir::math::Add.into_hir(), vec![])));
    reg.insert("Mul", |_, _| Ok((hir::math::Mul.into_hir(), vec![])));
    reg.insert("MatMul", |_, _| {
        Ok((expand(hir::matmul::MatMulInference::default()), vec![]))
    });
    reg.insert("Relu", |_, _| {
        Ok((expand(hir::activations::Clip::new(Some(0.0), None)), vec![]))
    });
    reg.insert("Where", |_, _| Ok((expand(hir::logic::Iff), vec![])));
    reg.insert("Identity", |_, _| {
        Ok((Box::<hir::identity::Identity>::default(), vec![]))
    });
    reg.insert("Gather", |_, node| {
        let axis = node.get_attr_opt("axis")?.unwrap_or(0);
        Ok((expand(hir::array::Gather::new(axis)), vec![]))
    });
    reg.insert("Concat", |_, node| {
        Ok((
            expand(hir::array::Concat::new(node.get_attr("axis")?)),
            vec![],
        ))
    });
    reg.insert("Reshape", |_, node| {
        let allowzero = node.get_attr_opt::<i64>("allowzero")?.unwrap_or(0) != 0;
        Ok((expand(hir::array::Reshape::new(allowzero)), vec![]))
    });
    // The check reads opsets 13 and later only, where Softmax is over one
    // axis (-1 unless given).
    reg.insert("Softmax", |_, node| {
        let axis = node.get_attr_opt("axis")?.unwrap_or(-1);
        Ok((expand(hir::nn::Softmax::new(axis)), vec![]))
    });
    reg.insert("Cast", cast_op);
    reg.insert("ReduceSum", reduce_sum);
    reg.insert("LayerNormalization", layer_norm);
    reg.insert("QuantizeLinear", quantize_linear);
    reg.insert("DequantizeLinear", dequantize_linear);
    reg.insert("MatMulInteger", |_, _| Ok((expand(MatMulInteger), vec![])));
    tract_onnx::Onnx {
        op_register: reg,
        ..tract_onnx::Onnx::default()
    }
}

/// An error naming the node, for what the exporter never writes.
fn unsupported(node: &NodeProto, what: &str) -> TractError {
    TractError::msg(format!(
        "{} {:?}: {what} is not supported",
        node.op_type, node.name
    ))
}

/// `Cast`: ONNX's int64 is tract's `TDim`, as tract-onnx has it.
fn cast_op(_: &ParsingContext, node: &NodeProto) -> Built {
    let mut to = node.get_attr::<DatumType>("to")?;
    if to == i64::datum_type() {
        to = TDim::datum_type();
    }
    Ok((Box::new(hir::cast::cast(to)), vec![]))
}

/// The constant behind a node's input (`ReduceSum`'s axes, a quantisation
/// node's scale and zero point), or an error naming which is not one.
fn constant(model: &TypedModel, input: OutletId, what: &str) -> TractResult<Arc<Tensor>> {
    model
        .outlet_fact(input)?
        .konst
        .clone()
        .with_context(|| format!("{what} is not a constant"))
}

// ---------------------------------------------------------------- ReduceSum

/// `ReduceSum` of opset 13: the axes are a constant second input.
fn reduce_sum(_: &ParsingContext, node: &NodeProto) -> Built {
    if node
        .get_attr_opt::<i64>("noop_with_empty_axes")?
        .unwrap_or(0)
        != 0
    {
        return Err(unsupported(node, "noop_with_empty_axes"));
    }
    let keep_dims = node.get_attr_opt("keepdims")?.unwrap_or(1i64) == 1;
    Ok((expand(ReduceSum { keep_dims }), vec![]))
}

#[derive(Debug, Clone)]
struct ReduceSum {
    keep_dims: bool,
}

impl ReduceSum {
    fn reduce(&self, axes: Vec<i64>) -> hir::nn::Reduce {
        hir::nn::Reduce::new(Some(axes), self.keep_dims, hir::nn::Reducer::Sum)
    }
}

/// `axes`, or every axis of a tensor of `rank` if there are none (an empty
/// `ReduceSum` axes input sums over all, as ONNX has it).
fn all_if_none(axes: Vec<i64>, rank: usize) -> Vec<i64> {
    if axes.is_empty() {
        (0..rank as i64).collect()
    } else {
        axes
    }
}

impl Expansion for ReduceSum {
    fn name(&self) -> StaticName {
        "Reduce13".into()
    }

    fn rules<'r, 'p: 'r, 's: 'r>(
        &'s self,
        s: &mut Solver<'r>,
        inputs: &'p [TensorProxy],
        outputs: &'p [TensorProxy],
    ) -> InferenceResult {
        check_input_arity(inputs, 2)?;
        check_output_arity(outputs, 1)?;
        s.equals(&inputs[0].datum_type, &outputs[0].datum_type)?;
        s.given_2(&inputs[0].rank, &inputs[1].value, move |s, rank, axes| {
            let axes = axes
                .cast_to::<i64>()?
                .try_as_plain_ram()?
                .as_slice::<i64>()?
                .to_vec();
            let axes = all_if_none(axes, rank as usize);
            if self.keep_dims {
                s.equals(&inputs[0].rank, &outputs[0].rank)?;
            } else {
                s.equals(inputs[0].rank.bex() - axes.len() as i64, &outputs[0].rank)?;
            }
            let op = self.reduce(axes);
            s.given(&inputs[0].shape, move |s, shape| {
                s.equals(&outputs[0].shape, op.output_shape(&shape))
            })
        })
    }

    fn wire(
        &self,
        prefix: &str,
        model: &mut TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<TVec<OutletId>> {
        let axes = constant(model, inputs[1], "ReduceSum: the axes input")?
            .try_as_plain_ram()?
            .as_slice::<i64>()?
            .to_vec();
        let axes = all_if_none(axes, model.outlet_fact(inputs[0])?.rank());
        self.reduce(axes).wire(prefix, model, &inputs[..1])
    }
}

// ------------------------------------------------------- LayerNormalization

/// `LayerNormalization` with its scale and bias, f32, one output.
fn layer_norm(_: &ParsingContext, node: &NodeProto) -> Built {
    if node
        .get_attr_opt::<DatumType>("stash_type")?
        .unwrap_or(DatumType::F32)
        != DatumType::F32
    {
        return Err(unsupported(node, "a stash type other than f32"));
    }
    Ok((
        expand(LayerNorm {
            axis: node.get_attr_opt("axis")?.unwrap_or(-1),
            epsilon: node.get_attr_opt("epsilon")?.unwrap_or(1e-5),
        }),
        vec![],
    ))
}

#[derive(Debug, Clone)]
struct LayerNorm {
    axis: isize,
    epsilon: f32,
}

impl Expansion for LayerNorm {
    fn name(&self) -> StaticName {
        "LayerNorm".into()
    }

    fn rules<'r, 'p: 'r, 's: 'r>(
        &'s self,
        s: &mut Solver<'r>,
        inputs: &'p [TensorProxy],
        outputs: &'p [TensorProxy],
    ) -> InferenceResult {
        check_input_arity(inputs, 3)?;
        check_output_arity(outputs, 1)?;
        for input in &inputs[1..] {
            s.equals(&inputs[0].datum_type, &input.datum_type)?;
        }
        s.equals(&inputs[0].datum_type, &outputs[0].datum_type)?;
        s.equals(&inputs[0].shape, &outputs[0].shape)?;
        Ok(())
    }

    /// tract-onnx's wiring, node for node, so that tract's optimiser
    /// recognises it and fuses it into its `LayerNorm` as it does there:
    /// `d = x − Σx/n`, `y = d / √(Σd²/n + ε) · scale + bias` over the axes
    /// from `axis` on. The casts to f32 are no-ops on f32 inputs and are
    /// kept only so that the wiring is the same.
    fn wire(
        &self,
        prefix: &str,
        model: &mut TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<TVec<OutletId>> {
        let broadcast = hir::logic::wire_with_rank_broadcast;
        let fact = model.outlet_fact(inputs[0])?.clone();
        let rank = fact.rank();
        let axis = if self.axis < 0 {
            (self.axis + rank as isize) as usize
        } else {
            self.axis as usize
        };
        let f32_dt = DatumType::F32;
        let x = model.wire_node(format!("{prefix}.cast_x"), cast(f32_dt), &inputs[..1])?;
        let scale = model.wire_node(format!("{prefix}.cast_scale"), cast(f32_dt), &[inputs[1]])?;
        let bias = model.wire_node(format!("{prefix}.cast_bias"), cast(f32_dt), &[inputs[2]])?;
        let axes: TVec<usize> = (axis..rank).collect();
        let sum_x = model.wire_node(
            format!("{prefix}.reduced_sum"),
            Reduce {
                axes: axes.clone(),
                reducer: Reducer::Sum,
            },
            &x,
        )?;
        let len = axes
            .iter()
            .map(|ax| fact.shape[*ax].clone())
            .product::<TDim>();
        let len = model.add_const(format!("{prefix}.len"), tensor0(len))?;
        let len = model.wire_node(format!("{prefix}.cast_len"), cast(f32_dt), &[len])?;
        let mean = broadcast(
            format!("{prefix}.reduced_mean_x"),
            model,
            div(),
            &[sum_x[0], len[0]],
        )?;
        let d = model.wire_node(format!("{prefix}.d"), sub(), &[x[0], mean[0]])?;
        let dd = model.wire_node(format!("{prefix}.dd"), square(), &d)?;
        let sum_dd = model.wire_node(
            format!("{prefix}.reduced_sum_dd"),
            Reduce {
                axes,
                reducer: Reducer::Sum,
            },
            &dd,
        )?;
        let var = broadcast(format!("{prefix}.var"), model, div(), &[sum_dd[0], len[0]])?;
        let epsilon = model.add_const(format!("{prefix}.epsilon"), tensor0(self.epsilon))?;
        let var_eps = broadcast(
            format!("{prefix}.var_eps"),
            model,
            add(),
            &[var[0], epsilon],
        )?;
        let inv_std_dev = model.wire_node(format!("{prefix}.inv_std_dev"), rsqrt(), &var_eps)?;
        let normalized = model.wire_node(
            format!("{prefix}.normalized"),
            mul(),
            &[d[0], inv_std_dev[0]],
        )?;
        let scaled = broadcast(
            format!("{prefix}.normalized_scaled"),
            model,
            mul(),
            &[normalized[0], scale[0]],
        )?;
        let y = broadcast(
            format!("{prefix}.y_internal"),
            model,
            add(),
            &[scaled[0], bias[0]],
        )?;
        model.wire_node(format!("{prefix}.cast_y"), cast(fact.datum_type), &y)
    }
}

// ------------------------------------------------ Quantize/DequantizeLinear

/// Refuses blocked quantisation (`block_size`, opset 21), which neither
/// quantisation builder reads.
fn unblocked(node: &NodeProto) -> TractResult<()> {
    if node.get_attr_opt::<i64>("block_size")?.unwrap_or(0) != 0 {
        return Err(unsupported(node, "blocked quantisation"));
    }
    Ok(())
}

/// `QuantizeLinear` to uint8 with one scale and one zero point.
fn quantize_linear(_: &ParsingContext, node: &NodeProto) -> Built {
    unblocked(node)?;
    Ok((expand(QuantizeLinear), vec![]))
}

#[derive(Debug, Clone)]
struct QuantizeLinear;

impl Expansion for QuantizeLinear {
    fn name(&self) -> StaticName {
        "QuantizeLinear".into()
    }

    fn rules<'r, 'p: 'r, 's: 'r>(
        &'s self,
        s: &mut Solver<'r>,
        inputs: &'p [TensorProxy],
        outputs: &'p [TensorProxy],
    ) -> InferenceResult {
        check_input_arity(inputs, 3)?;
        check_output_arity(outputs, 1)?;
        s.equals(&inputs[1].datum_type, f32::datum_type())?;
        s.equals(&inputs[2].datum_type, u8::datum_type())?;
        s.equals(&outputs[0].datum_type, u8::datum_type())?;
        s.equals(&inputs[0].shape, &outputs[0].shape)?;
        Ok(())
    }

    fn wire(
        &self,
        prefix: &str,
        model: &mut TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<TVec<OutletId>> {
        let scale = constant(model, inputs[1], "QuantizeLinear: y_scale")?;
        let zero_point = constant(model, inputs[2], "QuantizeLinear: y_zero_point")?;
        if scale.len() != 1 || zero_point.len() != 1 {
            bail!("QuantizeLinear {prefix}: per-axis quantisation is not supported");
        }
        let scale = scale.try_as_plain_ram()?.as_slice::<f32>()?[0].recip();
        let zero_point = zero_point.try_as_plain_ram()?.as_slice::<u8>()?[0];
        model.wire_node(prefix, quantize_linear_u8(scale, zero_point), &inputs[..1])
    }
}

/// `DequantizeLinear` of int8 weights, without a zero point (symmetric),
/// one scale or one per slice along `axis`.
fn dequantize_linear(_: &ParsingContext, node: &NodeProto) -> Built {
    unblocked(node)?;
    let axis = node.get_attr_opt("axis")?.unwrap_or(1);
    Ok((expand(DequantizeLinear { axis }), vec![]))
}

#[derive(Debug, Clone)]
struct DequantizeLinear {
    axis: i64,
}

impl Expansion for DequantizeLinear {
    fn name(&self) -> StaticName {
        "DequantizeLinear".into()
    }

    fn rules<'r, 'p: 'r, 's: 'r>(
        &'s self,
        s: &mut Solver<'r>,
        inputs: &'p [TensorProxy],
        outputs: &'p [TensorProxy],
    ) -> InferenceResult {
        check_input_arity(inputs, 2)?;
        check_output_arity(outputs, 1)?;
        s.equals(&inputs[1].datum_type, f32::datum_type())?;
        s.equals(&outputs[0].datum_type, f32::datum_type())?;
        s.equals(&inputs[0].shape, &outputs[0].shape)?;
        Ok(())
    }

    /// As tract-onnx: one scale is tract's `DequantizeLinearF32`; per-axis
    /// scales are `cast → − 0 → × scale`, the scales shaped to broadcast
    /// along `axis`. Both fold away at load, the weights being constants.
    fn wire(
        &self,
        prefix: &str,
        model: &mut TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<TVec<OutletId>> {
        let scales = constant(model, inputs[1], "DequantizeLinear: x_scale")?;
        if scales.len() == 1 {
            let scale = scales.try_as_plain_ram()?.as_slice::<f32>()?[0];
            return model.wire_node(prefix, DequantizeLinearF32::new(scale, 0), &inputs[..1]);
        }
        let rank = model.outlet_fact(inputs[0])?.rank();
        let axis = if self.axis < 0 {
            self.axis + rank as i64
        } else {
            self.axis
        };
        ensure!(
            (0..rank as i64).contains(&axis),
            "DequantizeLinear {prefix}: axis {} outside rank {rank}",
            self.axis
        );
        let per_axis = |t: &Tensor| -> TractResult<Tensor> {
            let mut shape = tvec![1; rank];
            shape[axis as usize] = t.len();
            t.cast_to::<f32>()?.into_owned().into_shape(&shape)
        };
        let scale = model.add_const(format!("{prefix}.scale"), per_axis(&scales)?)?;
        let zero = per_axis(&tensor0(0u8))?;
        let zero = model.add_const(format!("{prefix}.zero_point"), zero)?;
        let x = model.wire_node(format!("{prefix}.cast"), cast(DatumType::F32), &inputs[..1])?;
        let x = model.wire_node(format!("{prefix}.sub"), sub(), &[x[0], zero])?;
        model.wire_node(prefix, mul(), &[x[0], scale])
    }
}

// ------------------------------------------------------------ MatMulInteger

/// `MatMulInteger` of uint8 activations with their zero point by int8
/// weights (no zero point), int32 out.
#[derive(Debug, Clone)]
struct MatMulInteger;

impl Expansion for MatMulInteger {
    fn name(&self) -> StaticName {
        "MatMulInteger".into()
    }

    fn rules<'r, 'p: 'r, 's: 'r>(
        &'s self,
        s: &mut Solver<'r>,
        inputs: &'p [TensorProxy],
        outputs: &'p [TensorProxy],
    ) -> InferenceResult {
        check_input_arity(inputs, 3)?;
        check_output_arity(outputs, 1)?;
        s.equals(&outputs[0].datum_type, i32::datum_type())?;
        s.equals(&inputs[2].datum_type, &inputs[0].datum_type)?;
        s.given_2(&inputs[0].shape, &inputs[1].shape, move |s, a, b| {
            let (_, _, c, _) = hir::matmul::compute_shapes(a, b, false, false, false)?;
            s.equals(&outputs[0].shape, c)
        })
    }

    /// As tract-onnx: an `EinSum` over `mk,kn->mn` (leading axes linked)
    /// computing in int32, with its nine inputs: A, B, a zero bias, A's
    /// zero point and a unit scale, B's zero point 0 and a unit scale, and
    /// the output's zero point 0 and unit scale.
    fn wire(
        &self,
        prefix: &str,
        model: &mut TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<TVec<OutletId>> {
        let mut wires = hir::binary::wire_rank_broadcast(prefix, model, &inputs[..2])?;
        wires.push(model.add_const(format!("{prefix}.bias"), tensor0(0i32))?);
        wires.push(inputs[2]);
        wires.push(model.add_const(format!("{prefix}.a_scale"), tensor0(1f32))?);
        wires.push(model.add_const(format!("{prefix}.b0"), tensor0(0i32))?);
        wires.push(model.add_const(format!("{prefix}.b_scale"), tensor0(1f32))?);
        wires.push(model.add_const(format!("{prefix}.c0"), tensor0(0i32))?);
        wires.push(model.add_const(format!("{prefix}.c_scale"), tensor0(1f32))?);
        let rank = model.outlet_fact(wires[0])?.rank();
        // tract-onnx subtracts 2 unchecked here; an operand of rank 1 (which
        // no exporter writes) would wrap.
        ensure!(
            rank >= 2,
            "MatMulInteger {prefix}: operands of rank {rank}, expected at least 2"
        );
        let ranks = wires
            .iter()
            .map(|w| Ok(model.outlet_fact(*w)?.rank()))
            .collect::<TractResult<Vec<_>>>()?;
        let mut axes = AxesMapping::disconnected_for_ranks(&ranks, &ranks[..1])?
            .renaming((InOut::In(0), rank - 2), 'm')?
            .linking('m', (InOut::Out(0), rank - 2))?
            .renaming((InOut::In(1), rank - 1), 'n')?
            .linking('n', (InOut::Out(0), rank - 1))?
            .renaming((InOut::In(0), rank - 1), 'k')?
            .linking('k', (InOut::In(1), rank - 2))?;
        for ax in 0..rank - 2 {
            axes = axes
                .linking((InOut::In(0), ax), (InOut::In(1), ax))?
                .linking((InOut::In(0), ax), (InOut::Out(0), ax))?;
        }
        // A scale or zero point of rank 1 runs along m (A's, the output's)
        // or n (B's).
        for (input, axis) in [
            (2, 'm'),
            (3, 'm'),
            (4, 'm'),
            (5, 'n'),
            (6, 'n'),
            (7, 'm'),
            (8, 'm'),
        ] {
            if ranks[input] == 1 {
                axes = axes.linking(axis, (InOut::In(input), 0))?;
            }
        }
        let op = EinSum {
            axes,
            operating_dt: i32::datum_type(),
            q_params: Some(i32::datum_type()),
        };
        model.wire_node(prefix, op, &wires)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every operator the check accepts loads, and nothing else is
    /// registered.
    #[test]
    fn the_register_holds_what_the_check_accepts() {
        let framework = framework();
        let mut registered: Vec<&str> =
            framework.op_register.0.keys().map(String::as_str).collect();
        registered.sort_unstable();
        let accepted: Vec<&str> = super::super::check::OPERATORS.iter().map(|o| o.0).collect();
        assert_eq!(registered, accepted);
    }
}
