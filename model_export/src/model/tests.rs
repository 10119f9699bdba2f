use burn::module::Param;
use burn::tensor::activation::softmax;
use burn::tensor::{DType, Device, Int, Tensor, TensorData};
use firmware_agent::map::MAX_DEGREE;
use firmware_agent::observation::{EDGE_FEATURES, NODE_FEATURES};

use super::nets::*;
use super::*;
use crate::batch::ObsBatch;
use firmware_agent::belief::Belief;
use firmware_agent::map::shipped;
use firmware_agent::observation::{Observation, ObservationLimits};

fn device() -> Device {
    Device::flex()
}

/// Cumberland observations at a few nodes and times.
fn cumberland_batch(graphs: usize) -> ObsBatch {
    let m = shipped("cumberland").unwrap();
    let n = m.node_count();
    let mut b = Belief::new(n);
    for u in 0..n {
        b.record_visit(u as u16, (u * 7 % 13) as f64);
    }
    let mut o = Observation::new(ObservationLimits::default());
    let mut batch = ObsBatch::new();
    let observable: Vec<bool> = (0..n).map(|u| u % 3 != 0).collect();
    for g in 0..graphs {
        o.build(
            &m,
            &b,
            20.0 + g as f64,
            (g * 11 % n) as u16,
            &observable,
            &[],
        )
        .unwrap();
        batch.push(&o);
    }
    batch
}

fn host(t: Tensor<2>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().unwrap()
}

#[test]
fn shapes_and_masking() {
    let dev = device();
    let actor = Actor::seeded(&ActorConfig::lean(), 3, &dev);
    let batch = cumberland_batch(4);
    let logits = actor.logits(&batch, &dev);
    assert_eq!(logits.dims(), [4, MAX_DEGREE]);
    let p = host(softmax(logits, 1));
    for g in 0..4 {
        let row = &p[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
        let mask = &batch.action_mask[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
        assert!(mask.iter().any(|&m| m) && mask.iter().any(|&m| !m));
        let total: f32 = row.iter().sum();
        assert!((total - 1.0).abs() < 1e-5, "{total}");
        for (&pi, &m) in row.iter().zip(mask) {
            assert!(pi.is_finite());
            if m {
                assert!(pi > 1e-3, "a valid slot has probability {pi}");
            } else {
                assert!(pi < 1e-30, "a masked slot has probability {pi}");
            }
        }
    }
    let critic = Critic::seeded(&CriticConfig::lean(), 10, 1, &dev);
    let v = critic.values(Tensor::ones([3, 10], &dev));
    assert_eq!(v.dims(), [3]);
}

#[test]
fn the_lean_preset_is_small_and_the_paper_preset_matches_the_reference() {
    let dev = device();
    let lean = Actor::new(&ActorConfig::lean(), &dev);
    assert_eq!(parameter_count(&lean), 25_168);
    let paper = Actor::new(&ActorConfig::paper(), &dev);
    // GNN (with the edge block concatenated, not overwriting channels):
    // 2 944 (10 node features) + 9 × 33 152 + JK 163 968; scorer 66 048 + 2 × 262 656 + 513;
    // selector 8 192 + 1 024 + 3 × (262 656 + 1 024); head 7 695.
    let gnn = 2_944 + 9 * 33_152 + 163_968;
    let scorer = 66_048 + 2 * 262_656 + 513;
    let selector = 8_192 + 1_024 + 3 * (262_656 + 1_024) + 7_695;
    assert_eq!(parameter_count(&paper), gnn + scorer + selector);
}

#[test]
fn same_seed_same_weights_other_seed_other_weights() {
    let dev = device();
    let batch = cumberland_batch(2);
    let a = host(Actor::seeded(&ActorConfig::lean(), 9, &dev).logits(&batch, &dev));
    let b = host(Actor::seeded(&ActorConfig::lean(), 9, &dev).logits(&batch, &dev));
    let c = host(Actor::seeded(&ActorConfig::lean(), 10, &dev).logits(&batch, &dev));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn orthogonal_init_is_orthogonal() {
    let mut init = Init::new(1);
    for (d_in, d_out) in [(6, 4), (4, 6), (5, 5), (64, 48)] {
        let w = init.orthogonal(d_in, d_out, 2.0);
        // Gram matrix over the shorter side = gain² · I.
        let (k, n) = (d_in.min(d_out), d_in.max(d_out));
        for a in 0..k {
            for b in 0..k {
                let dot: f64 = (0..n)
                    .map(|i| {
                        if d_in >= d_out {
                            w[i * d_out + a] * w[i * d_out + b]
                        } else {
                            w[a * d_out + i] * w[b * d_out + i]
                        }
                    })
                    .sum();
                let want = if a == b { 4.0 } else { 0.0 };
                assert!(
                    (dot - want).abs() < 1e-9,
                    "{d_in}×{d_out} [{a},{b}] = {dot}"
                );
            }
        }
    }
}

/// Renumbering the rows of the batch (map and agent nodes) and shuffling
/// the edge order must not change the logits: sum aggregation is
/// permutation invariant and the slots follow the action order.
#[test]
fn renumbering_nodes_keeps_the_probabilities() {
    let dev = device();
    let actor = Actor::seeded(&ActorConfig::lean(), 5, &dev);
    let batch = cumberland_batch(3);
    let n = batch.nodes;
    let perm: Vec<usize> = (0..n).map(|i| (i * 37 + 11) % n).collect(); // 37 ⟂ n
    {
        let mut seen = vec![false; n];
        perm.iter().for_each(|&p| seen[p] = true);
        assert!(seen.iter().all(|&s| s), "not a permutation of {n}");
    }
    let mut shuffled = batch.clone();
    for (old, &new) in perm.iter().enumerate() {
        shuffled.node_features[new * NODE_FEATURES..(new + 1) * NODE_FEATURES]
            .copy_from_slice(&batch.node_features[old * NODE_FEATURES..(old + 1) * NODE_FEATURES]);
    }
    let e = batch.edges();
    let order: Vec<usize> = (0..e).rev().collect();
    for (k, &old) in order.iter().enumerate() {
        shuffled.edge_source[k] = perm[batch.edge_source[old] as usize] as i64;
        shuffled.edge_target[k] = perm[batch.edge_target[old] as usize] as i64;
        shuffled.edge_features[k * EDGE_FEATURES..(k + 1) * EDGE_FEATURES]
            .copy_from_slice(&batch.edge_features[old * EDGE_FEATURES..(old + 1) * EDGE_FEATURES]);
    }
    for r in shuffled.action_rows.iter_mut() {
        *r = perm[*r as usize] as i64;
    }
    let a = host(softmax(actor.logits(&batch, &dev), 1));
    let b = host(softmax(actor.logits(&shuffled, &dev), 1));
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-5, "{x} vs {y}");
    }
}

#[test]
fn bad_batches_are_refused() {
    let dev = device();
    let actor = Actor::new(&ActorConfig::lean(), &dev);
    let good = cumberland_batch(1);
    assert_eq!(
        actor.try_logits(&ObsBatch::new(), &dev).unwrap_err(),
        BatchError::Empty
    );
    let mut b = good.clone();
    b.edge_target[3] = good.nodes as i64;
    assert!(matches!(
        actor.try_logits(&b, &dev),
        Err(BatchError::Index {
            what: "edge_target",
            at: 3,
            ..
        })
    ));
    let mut b = good.clone();
    b.node_features[2] = f32::NAN;
    assert!(matches!(
        actor.try_logits(&b, &dev),
        Err(BatchError::NotFinite { .. })
    ));
    let mut b = good;
    b.action_mask.pop();
    assert!(matches!(
        actor.try_logits(&b, &dev),
        Err(BatchError::Length { .. })
    ));
}

/// A host (f64) reference of one layer: the semantics, written out.
fn layer_reference(
    h: &[f64],
    d_in: usize,
    ef: &[f64],
    src: &[i64],
    dst: &[i64],
    w: &LayerWeights,
    d_out: usize,
) -> Vec<f64> {
    let n = h.len() / d_in;
    let mut out = vec![0.0; n * d_out];
    for i in 0..n {
        for o in 0..d_out {
            let mut s = w.bias[o];
            for k in 0..d_in {
                s += h[i * d_in + k] * w.root[k * d_out + o];
            }
            out[i * d_out + o] = s;
        }
    }
    for e in 0..src.len() {
        let (s, t) = (src[e] as usize, dst[e] as usize);
        for o in 0..d_out {
            let mut m = 0.0;
            for k in 0..d_in {
                m += h[s * d_in + k] * w.node[k * d_out + o];
            }
            for k in 0..EDGE_FEATURES {
                m += ef[e * EDGE_FEATURES + k] * w.edge[k * d_out + o];
            }
            out[t * d_out + o] += m;
        }
    }
    out.iter().map(|&x| x.max(0.0)).collect()
}

#[derive(Clone)]
struct LayerWeights {
    node: Vec<f64>,
    edge: Vec<f64>,
    root: Vec<f64>,
    bias: Vec<f64>,
}

fn layer_f64(w: &LayerWeights, d_in: usize, d_out: usize, dev: &Device) -> SageLayer {
    let l = |v: &Vec<f64>, b: Option<&Vec<f64>>, i| {
        linear_from(v.clone(), b.cloned(), i, d_out, DType::F64, dev)
    };
    SageLayer {
        lin_node: l(&w.node, None, d_in),
        lin_edge: l(&w.edge, None, EDGE_FEATURES),
        lin_root: l(&w.root, Some(&w.bias), d_in),
    }
}

/// Autodiff gradients of one message-passing layer against central
/// differences, in f64, on a 3-node graph where node 2 receives two
/// messages (a scatter that assigned instead of adding, or that
/// aggregated at the source, fails both the forward and the gradients).
#[test]
fn one_layer_matches_the_reference_and_finite_differences() {
    let dev = Device::flex().autodiff();
    assert!(dev.supports_dtype(DType::F64));
    let (d_in, d_out) = (3, 4);
    let mut init = Init::new(42);
    let w = LayerWeights {
        node: init.uniform(d_in * d_out, 1.0),
        edge: init.uniform(EDGE_FEATURES * d_out, 1.0),
        root: init.uniform(d_in * d_out, 1.0),
        bias: init.uniform(d_out, 0.5),
    };
    let h = vec![0.3, -0.7, 1.1, 0.9, 0.2, -0.4, -0.5, 0.8, 0.6];
    let src = vec![0i64, 1, 1, 2, 0];
    let dst = vec![1i64, 0, 2, 1, 2];
    let ef = vec![0.5, 0.0, 0.5, 0.0, 1.0, 1.0, 1.0, 0.0, 0.25, -1.0];
    let coef = init.uniform(3 * d_out, 1.0);
    let f64t2 = |v: &Vec<f64>, s: [usize; 2]| {
        Tensor::<2>::from_data(TensorData::new(v.clone(), s), (&dev, DType::F64))
    };
    let ints =
        |v: &Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(v.clone(), [v.len()]), &dev);
    let loss_of = |layer: &SageLayer| {
        let out = layer.forward(
            f64t2(&h, [3, d_in]),
            f64t2(&ef, [5, EDGE_FEATURES]),
            ints(&src),
            ints(&dst),
        );
        (out.clone() * f64t2(&coef, [3, d_out])).sum()
    };
    // Forward against the host reference.
    let layer = layer_f64(&w, d_in, d_out, &dev);
    let out = layer
        .forward(
            f64t2(&h, [3, d_in]),
            f64t2(&ef, [5, EDGE_FEATURES]),
            ints(&src),
            ints(&dst),
        )
        .try_into_vec_as::<f64>()
        .unwrap();
    let want = layer_reference(&h, d_in, &ef, &src, &dst, &w, d_out);
    assert!(
        want.iter().filter(|&&x| x > 0.0).count() >= 4,
        "too many dead units: {want:?}"
    );
    for (a, b) in out.iter().zip(&want) {
        assert!((a - b).abs() < 1e-12, "{out:?} vs {want:?}");
    }
    // Gradients.
    let grads = loss_of(&layer).backward();
    let g = |p: &Param<Tensor<2>>| {
        p.val()
            .grad(&grads)
            .unwrap()
            .try_into_vec_as::<f64>()
            .unwrap()
    };
    let auto = [
        g(&layer.lin_node.weight),
        g(&layer.lin_edge.weight),
        g(&layer.lin_root.weight),
        layer
            .lin_root
            .bias
            .as_ref()
            .unwrap()
            .val()
            .grad(&grads)
            .unwrap()
            .try_into_vec_as::<f64>()
            .unwrap(),
    ];
    let eps = 1e-6;
    let f = |w: &LayerWeights| loss_of(&layer_f64(w, d_in, d_out, &dev)).into_scalar::<f64>();
    let mut checked = 0;
    for (which, grad) in auto.iter().enumerate() {
        for idx in [0, grad.len() / 2, grad.len() - 1] {
            let bump = |delta: f64| {
                let mut v = w.clone();
                let slot = match which {
                    0 => &mut v.node,
                    1 => &mut v.edge,
                    2 => &mut v.root,
                    _ => &mut v.bias,
                };
                slot[idx] += delta;
                v
            };
            let numeric = (f(&bump(eps)) - f(&bump(-eps))) / (2.0 * eps);
            assert!(
                (numeric - grad[idx]).abs() < 1e-6 * (1.0 + numeric.abs()),
                "param {which}[{idx}]: autodiff {} vs numeric {numeric}",
                grad[idx]
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 12);
}

#[test]
fn save_then_load_gives_the_same_logits_and_values() {
    let dev = device();
    let dir = std::env::temp_dir().join(format!("magec-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let batch = cumberland_batch(3);
    let actor = Actor::seeded(&ActorConfig::lean(), 77, &dev);
    let path = dir.join("actor.safetensors");
    actor.save(&path).unwrap();
    actor.save(&path).unwrap(); // overwriting is fine
    let loaded = Actor::load(&path, &dev).unwrap();
    assert_eq!(loaded.config(), &ActorConfig::lean());
    assert_eq!(
        host(actor.logits(&batch, &dev)),
        host(loaded.logits(&batch, &dev))
    );

    let critic = Critic::seeded(&CriticConfig::lean(), 12, 4, &dev);
    let cpath = dir.join("critic.safetensors");
    critic.save(&cpath).unwrap();
    let back = Critic::load(&cpath, &dev).unwrap();
    let s = Tensor::<2>::from_data(
        TensorData::new((0..24).map(|i| i as f32 * 0.1).collect::<Vec<_>>(), [2, 12]),
        &dev,
    );
    assert_eq!(
        critic.values(s.clone()).try_into_vec_as::<f32>().unwrap(),
        back.values(s).try_into_vec_as::<f32>().unwrap()
    );
    // A critic file is not an actor, and vice versa.
    assert!(Actor::load(&cpath, &dev).is_err());
    assert!(Critic::load(&path, &dev).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn corrupt_checkpoints_are_errors() {
    let dev = device();
    let dir = std::env::temp_dir().join(format!("magec-corrupt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("actor.safetensors");
    Actor::new(&ActorConfig::lean(), &dev).save(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    let bad = dir.join("bad.safetensors");
    let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let mut cases: Vec<Vec<u8>> = vec![
        Vec::new(),
        b"hello".to_vec(),
        good[..good.len() / 2].to_vec(), // truncated data
        good[..8 + n / 2].to_vec(),      // truncated header
        u64::MAX.to_le_bytes().to_vec(), // absurd header length
    ];
    let mut flipped = good.clone();
    flipped[8 + n / 3] ^= 0x55; // header no longer JSON (or no longer valid)
    cases.push(flipped);
    // A configuration asking for absurd sizes.
    let text = String::from_utf8_lossy(&good[8..8 + n]).into_owned();
    let huge = text.replace("\\\"hidden\\\":32", "\\\"hidden\\\":99999999");
    assert_ne!(huge, text, "the config is in the metadata");
    let mut h = (huge.len() as u64).to_le_bytes().to_vec();
    h.extend_from_slice(huge.as_bytes());
    h.extend_from_slice(&good[8 + n..]);
    cases.push(h);
    // The wrong shapes: a wider actor's tensors under the lean config.
    let wide = ActorConfig {
        hidden: 48,
        ..ActorConfig::lean()
    };
    let paper = dir.join("wide.safetensors");
    Actor::new(&wide, &dev).save(&paper).unwrap();
    let p = std::fs::read(&paper).unwrap();
    let pn = u64::from_le_bytes(p[..8].try_into().unwrap()) as usize;
    let ptext = String::from_utf8_lossy(&p[8..8 + pn]).into_owned();
    let lean_json = to_json(&ActorConfig::lean()).replace('"', "\\\"");
    let paper_json = to_json(&wide).replace('"', "\\\"");
    let swapped = ptext.replace(&paper_json, &lean_json);
    assert_ne!(swapped, ptext);
    // Same length header keeps the offsets right only if padded.
    let mut swapped = swapped.into_bytes();
    swapped.resize(pn, b' ');
    let mut s = (pn as u64).to_le_bytes().to_vec();
    s.extend_from_slice(&swapped);
    s.extend_from_slice(&p[8 + pn..]);
    cases.push(s);
    for (i, bytes) in cases.iter().enumerate() {
        std::fs::write(&bad, bytes).unwrap();
        let r = Actor::load(&bad, &dev);
        assert!(r.is_err(), "case {i} loaded");
    }
    assert!(matches!(
        Actor::load(&dir.join("missing"), &dev),
        Err(CheckpointError::Io { .. })
    ));
    std::fs::remove_dir_all(&dir).ok();
}
