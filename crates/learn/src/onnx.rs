//! Export of the actor with its observation normaliser as an ONNX model (opset 13):
//! `obs → (obs − mean) / (√var + ε) → clip(±c) → Gemm → Elu → … → Gemm → actions`.
//! The protobuf is written directly (a plain MLP needs a handful of message types).

use crate::ppo::ActorCritic;

/// Protobuf wire-format writer for the few ONNX messages needed.
#[derive(Default)]
struct Pb(Vec<u8>);

impl Pb {
    fn varint(&mut self, mut v: u64) {
        loop {
            let byte = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                self.0.push(byte);
                break;
            }
            self.0.push(byte | 0x80);
        }
    }
    fn key(&mut self, field: u32, wire: u32) {
        self.varint(u64::from(field << 3 | wire));
    }
    fn int(&mut self, field: u32, v: i64) {
        self.key(field, 0);
        self.varint(v as u64);
    }
    fn bytes(&mut self, field: u32, b: &[u8]) {
        self.key(field, 2);
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
    }
    fn string(&mut self, field: u32, s: &str) {
        self.bytes(field, s.as_bytes());
    }
    fn message(&mut self, field: u32, m: Pb) {
        self.bytes(field, &m.0);
    }
    fn float(&mut self, field: u32, v: f32) {
        self.key(field, 5);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
}

const FLOAT: i64 = 1;

/// TensorProto: a float initializer.
fn tensor(name: &str, dims: &[usize], data: &[f32]) -> Pb {
    let mut t = Pb::default();
    for d in dims {
        t.int(1, *d as i64);
    }
    t.int(2, FLOAT);
    t.string(8, name);
    let raw: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
    t.bytes(9, &raw);
    t
}

/// NodeProto with optional int and float attributes.
fn node(
    op: &str,
    name: &str,
    inputs: &[&str],
    output: &str,
    ints: &[(&str, i64)],
    floats: &[(&str, f32)],
) -> Pb {
    let mut n = Pb::default();
    for i in inputs {
        n.string(1, i);
    }
    n.string(2, output);
    n.string(3, name);
    n.string(4, op);
    for (k, v) in ints {
        let mut a = Pb::default();
        a.string(1, k);
        a.int(3, *v);
        a.int(20, 2); // AttributeType INT
        n.message(5, a);
    }
    for (k, v) in floats {
        let mut a = Pb::default();
        a.string(1, k);
        a.float(2, *v);
        a.int(20, 1); // AttributeType FLOAT
        n.message(5, a);
    }
    n
}

/// ValueInfoProto of a float tensor `[batch, width]` with a symbolic batch.
fn value_info(name: &str, width: usize) -> Pb {
    let mut dim_batch = Pb::default();
    dim_batch.string(2, "batch");
    let mut dim_width = Pb::default();
    dim_width.int(1, width as i64);
    let mut shape = Pb::default();
    shape.message(1, dim_batch);
    shape.message(1, dim_width);
    let mut tensor_type = Pb::default();
    tensor_type.int(1, FLOAT);
    tensor_type.message(2, shape);
    let mut ty = Pb::default();
    ty.message(1, tensor_type);
    let mut v = Pb::default();
    v.string(1, name);
    v.message(2, ty);
    v
}

/// The ONNX model bytes of the policy's deterministic action: input `obs` `[batch, num_obs]`,
/// output `actions` `[batch, num_actions]`, with `metadata` as the model's `metadata_props`
/// (`task::deployment::deployment_metadata`).
pub fn export_actor(policy: &ActorCritic, metadata: &[(String, String)]) -> Vec<u8> {
    let norm = &policy.obs_normalizer;
    let actor = &policy.actor;
    let mut graph = Pb::default();
    let mean: Vec<f32> = norm.mean.iter().map(|v| *v as f32).collect();
    let scale: Vec<f32> =
        norm.var.iter().map(|v| (v.sqrt() + crate::normalizer::NORMALIZER_EPS) as f32).collect();
    let d = norm.dim();
    let mut inits = vec![
        tensor("obs_mean", &[d], &mean),
        tensor("obs_scale", &[d], &scale),
        tensor("clip_min", &[], &[-norm.clip as f32]),
        tensor("clip_max", &[], &[norm.clip as f32]),
    ];
    let mut nodes = vec![
        node("Sub", "center", &["obs", "obs_mean"], "centered", &[], &[]),
        node("Div", "scale", &["centered", "obs_scale"], "scaled", &[], &[]),
        node("Clip", "clip", &["scaled", "clip_min", "clip_max"], "x0", &[], &[]),
    ];
    let layers = actor.num_layers();
    for l in 0..layers {
        let (w, b) = (format!("W{l}"), format!("b{l}"));
        inits.push(tensor(&w, &[actor.sizes[l + 1], actor.sizes[l]], &actor.weights[l]));
        inits.push(tensor(&b, &[actor.sizes[l + 1]], &actor.biases[l]));
        let input = format!("x{l}");
        let last = l + 1 == layers;
        let z = if last { "actions".to_string() } else { format!("z{l}") };
        nodes.push(node("Gemm", &format!("linear{l}"), &[&input, &w, &b], &z, &[("transB", 1)], &[]));
        if !last {
            nodes.push(node(
                "Elu",
                &format!("elu{l}"),
                &[&z],
                &format!("x{}", l + 1),
                &[],
                &[("alpha", 1.0)],
            ));
        }
    }
    for n in nodes {
        graph.message(1, n);
    }
    graph.string(2, "imfloco_actor");
    for t in inits {
        graph.message(5, t);
    }
    graph.message(11, value_info("obs", actor.input_dim()));
    graph.message(12, value_info("actions", actor.output_dim()));
    let mut opset = Pb::default();
    opset.string(1, "");
    opset.int(2, 13);
    let mut model = Pb::default();
    model.int(1, 8); // IR version
    model.string(2, "imfloco");
    model.message(7, graph);
    model.message(8, opset);
    for (k, v) in metadata {
        let mut entry = Pb::default();
        entry.string(1, k);
        entry.string(2, v);
        model.message(14, entry); // metadata_props: StringStringEntryProto
    }
    model.0
}
