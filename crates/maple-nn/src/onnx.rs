//! ONNX export of the engine's layers: an [`OnnxGraph`] collects nodes and initialisers,
//! [`Linear`], [`Mlp`], [`Activation`] and one [`Gru`] step add themselves to it, and
//! [`OnnxGraph::to_model`] writes the `ModelProto` bytes (hand-written protobuf through
//! [`maple_core::proto`]; no ONNX dependency).
//!
//! Operator set: the default domain at [`OPSET`] — `Gemm` (with `transB = 1`, so weights keep
//! the engine's `[out, in]` layout), `Relu`, `Tanh`, `Sigmoid`, `Add`, `Sub`, `Mul`, `Concat`,
//! `Clip` (bounds as inputs, the opset-11+ form). The batch dimension of every input and output
//! is the symbolic `batch`. The graphs compute what the engine computes; the only differences
//! are the runtime's own `tanh`, `sigmoid` and summation order (the engine's are within a few
//! ulps, see [`crate::fastmath`]).

use maple_core::proto::Proto;

use crate::activation::Activation;
use crate::gru::Gru;
use crate::heads::TanhGaussian;
use crate::linear::Linear;
use crate::mlp::Mlp;

/// The ONNX operator-set version the graphs use (default domain).
pub const OPSET: i64 = 17;
/// The ONNX IR version written (IR 8 goes with opsets up to 17/18).
pub const IR_VERSION: i64 = 8;

/// `TensorProto.DataType.FLOAT`.
const FLOAT: i64 = 1;

/// An integer attribute of a node.
#[derive(Clone, Debug)]
struct IntAttr {
    name: &'static str,
    value: i64,
}

#[derive(Clone, Debug)]
struct Node {
    op: &'static str,
    name: String,
    inputs: Vec<String>,
    outputs: Vec<String>,
    attrs: Vec<IntAttr>,
}

/// A float tensor stored in the graph.
#[derive(Clone, Debug)]
struct Initializer {
    name: String,
    dims: Vec<i64>,
    data: Vec<f32>,
}

/// A graph input or output: a float tensor `[batch, width]`.
#[derive(Clone, Debug)]
struct Port {
    name: String,
    width: usize,
    doc: String,
}

/// An ONNX graph under construction. Value names are made unique by a counter, so layers can
/// be added in any number.
#[derive(Clone, Debug, Default)]
pub struct OnnxGraph {
    nodes: Vec<Node>,
    inits: Vec<Initializer>,
    inputs: Vec<Port>,
    outputs: Vec<Port>,
    counter: usize,
}

impl OnnxGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of nodes so far.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// The graph inputs' names, in declaration order.
    pub fn input_names(&self) -> Vec<&str> {
        self.inputs.iter().map(|p| p.name.as_str()).collect()
    }

    /// The graph outputs' names, in declaration order.
    pub fn output_names(&self) -> Vec<&str> {
        self.outputs.iter().map(|p| p.name.as_str()).collect()
    }

    /// Number of stored parameters (floats) so far.
    pub fn parameter_count(&self) -> usize {
        self.inits.iter().map(|i| i.data.len()).sum()
    }

    fn fresh(&mut self, stem: &str) -> String {
        self.counter += 1;
        format!("{stem}_{}", self.counter)
    }

    /// Declares a graph input `[batch, width]` and returns its value name (`name`).
    pub fn input(&mut self, name: &str, width: usize, doc: &str) -> String {
        self.inputs.push(Port { name: name.into(), width, doc: doc.into() });
        name.into()
    }

    /// Makes `value` the graph output `name` (`[batch, width]`), through an `Identity` node
    /// when the names differ.
    pub fn output(&mut self, value: &str, name: &str, width: usize, doc: &str) {
        if value != name {
            self.node("Identity", &[value], name, &[]);
        }
        self.outputs.push(Port { name: name.into(), width, doc: doc.into() });
    }

    /// Stores a float tensor and returns its name (made unique from `stem`).
    pub fn constant(&mut self, stem: &str, dims: &[usize], data: Vec<f32>) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let name = self.fresh(stem);
        let dims = dims.iter().map(|&d| d as i64).collect();
        self.inits.push(Initializer { name: name.clone(), dims, data });
        name
    }

    /// Adds a node with one output named `out`; returns `out`.
    fn node(&mut self, op: &'static str, inputs: &[&str], out: &str, attrs: &[IntAttr]) -> String {
        let name = format!("{op}_{}", self.nodes.len());
        self.nodes.push(Node {
            op,
            name,
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            outputs: vec![out.to_string()],
            attrs: attrs.to_vec(),
        });
        out.to_string()
    }

    /// `op(inputs…)` into a fresh value.
    pub fn op(&mut self, op: &'static str, inputs: &[&str]) -> String {
        let out = self.fresh(&op.to_lowercase());
        self.node(op, inputs, &out, &[])
    }

    /// `Concat` of `[batch, ·]` values along the feature axis.
    pub fn concat(&mut self, inputs: &[&str]) -> String {
        let out = self.fresh("concat");
        self.node("Concat", inputs, &out, &[IntAttr { name: "axis", value: 1 }])
    }

    /// `x · Wᵀ + b` for `W [out, in]` (`Gemm` with `transB = 1`).
    pub fn gemm(&mut self, x: &str, w: &str, b: &str) -> String {
        let out = self.fresh("gemm");
        self.node("Gemm", &[x, w, b], &out, &[IntAttr { name: "transB", value: 1 }])
    }

    /// `min(max(x, lo), hi)`.
    pub fn clip(&mut self, x: &str, lo: f32, hi: f32) -> String {
        let lo = self.constant("clip_lo", &[], vec![lo]);
        let hi = self.constant("clip_hi", &[], vec![hi]);
        self.op("Clip", &[x, &lo, &hi])
    }

    /// The `ModelProto` bytes: this graph named `graph_name`, the default-domain [`OPSET`],
    /// `producer` (name, version) and `metadata` as the model's `metadata_props`.
    pub fn to_model(
        &self,
        graph_name: &str,
        producer: (&str, &str),
        metadata: &[(String, String)],
    ) -> Vec<u8> {
        let mut g = Proto::new();
        for n in &self.nodes {
            let mut m = Proto::new();
            for i in &n.inputs {
                m.string(1, i);
            }
            for o in &n.outputs {
                m.string(2, o);
            }
            m.string(3, &n.name);
            m.string(4, n.op);
            for a in &n.attrs {
                let mut at = Proto::new();
                at.string(1, a.name);
                at.int(3, a.value);
                at.int(20, 2); // AttributeType.INT
                m.message(5, &at);
            }
            g.message(1, &m);
        }
        g.string(2, graph_name);
        for t in &self.inits {
            let mut m = Proto::new();
            m.packed_ints(1, &t.dims);
            m.int(2, FLOAT);
            m.string(8, &t.name);
            let raw: Vec<u8> = t.data.iter().flat_map(|v| v.to_le_bytes()).collect();
            m.bytes(9, &raw);
            g.message(5, &m);
        }
        for (field, ports) in [(11, &self.inputs), (12, &self.outputs)] {
            for p in ports {
                g.message(field, &port_proto(p));
            }
        }
        let mut model = Proto::new();
        model.int(1, IR_VERSION);
        model.string(2, producer.0);
        model.string(3, producer.1);
        model.message(7, &g);
        let mut opset = Proto::new();
        opset.string(1, "");
        opset.int(2, OPSET);
        model.message(8, &opset);
        for (k, v) in metadata {
            let mut e = Proto::new();
            e.string(1, k);
            e.string(2, v);
            model.message(14, &e);
        }
        model.into_bytes()
    }
}

/// `ValueInfoProto` of a float `[batch, width]` tensor.
fn port_proto(p: &Port) -> Proto {
    let mut batch = Proto::new();
    batch.string(2, "batch");
    let mut width = Proto::new();
    width.int(1, p.width as i64);
    let mut shape = Proto::new();
    shape.message(1, &batch);
    shape.message(1, &width);
    let mut tensor = Proto::new();
    tensor.int(1, FLOAT);
    tensor.message(2, &shape);
    let mut ty = Proto::new();
    ty.message(1, &tensor);
    let mut v = Proto::new();
    v.string(1, &p.name);
    v.message(2, &ty);
    if !p.doc.is_empty() {
        v.string(3, &p.doc);
    }
    v
}

impl Activation {
    /// Applies the activation to `x` in `g` (no node for [`Activation::Identity`]).
    pub fn onnx(self, g: &mut OnnxGraph, x: &str) -> String {
        match self {
            Activation::Identity => x.to_string(),
            Activation::Relu => g.op("Relu", &[x]),
            Activation::Tanh => g.op("Tanh", &[x]),
            Activation::Sigmoid => g.op("Sigmoid", &[x]),
            Activation::Swish => {
                let s = g.op("Sigmoid", &[x]);
                g.op("Mul", &[x, &s])
            }
        }
    }
}

impl Linear {
    /// `x · Wᵀ + b` in `g` with this layer's parameters from `p`, keeping only the output rows
    /// `rows` (the whole layer for `0..out_dim`).
    pub fn onnx(
        &self,
        g: &mut OnnxGraph,
        p: &[f32],
        x: &str,
        stem: &str,
        rows: std::ops::Range<usize>,
    ) -> String {
        let w = self.weight.of(p)[rows.start * self.in_dim..rows.end * self.in_dim].to_vec();
        let b = self.bias.of(p)[rows.clone()].to_vec();
        let w = g.constant(&format!("{stem}_weight"), &[rows.len(), self.in_dim], w);
        let b = g.constant(&format!("{stem}_bias"), &[rows.len()], b);
        g.gemm(x, &w, &b)
    }
}

impl Mlp {
    /// The network on `x` in `g` (parameters from `p`), its last layer restricted to the output
    /// columns `out_cols` (all of them for `0..out_dim`: e.g. only the mean half of a Gaussian
    /// head). The output activation is applied to those columns.
    pub fn onnx(
        &self,
        g: &mut OnnxGraph,
        p: &[f32],
        x: &str,
        stem: &str,
        out_cols: std::ops::Range<usize>,
    ) -> String {
        let last = self.layers.len() - 1;
        let mut h = x.to_string();
        for (i, l) in self.layers.iter().enumerate() {
            let name = format!("{stem}_fc{i}");
            if i < last {
                h = l.onnx(g, p, &h, &name, 0..l.out_dim);
                h = self.hidden_act.onnx(g, &h);
            } else {
                h = l.onnx(g, p, &h, &name, out_cols.clone());
                h = self.out_act.onnx(g, &h);
            }
        }
        h
    }
}

impl Gru {
    /// One step `h_t = GRU(x_t, h_{t−1})` in `g` (the formulation of the engine's GRU: gates r,
    /// z, n with `W_hn h + b_hn` inside the reset product), parameters from `p`; `x` is
    /// `[batch, in_dim]`, `h` is `[batch, hidden]`. Each gate's weights are stored as their own
    /// initialiser (three `Gemm`s per side), so no `Split` is needed.
    pub fn onnx_step(&self, g: &mut OnnxGraph, p: &[f32], x: &str, h: &str, stem: &str) -> String {
        let (hd, inw) = (self.hidden, self.in_dim);
        let (w_ih, w_hh, b_ih, b_hh) =
            (self.w_ih.of(p), self.w_hh.of(p), self.b_ih.of(p), self.b_hh.of(p));
        let mut gate = |k: usize, name: &str| {
            let rows = k * hd..(k + 1) * hd;
            let wi = w_ih[rows.start * inw..rows.end * inw].to_vec();
            let wh = w_hh[rows.start * hd..rows.end * hd].to_vec();
            let wi = g.constant(&format!("{stem}_w_i{name}"), &[hd, inw], wi);
            let bi = g.constant(&format!("{stem}_b_i{name}"), &[hd], b_ih[rows.clone()].to_vec());
            let wh = g.constant(&format!("{stem}_w_h{name}"), &[hd, hd], wh);
            let bh = g.constant(&format!("{stem}_b_h{name}"), &[hd], b_hh[rows].to_vec());
            (g.gemm(x, &wi, &bi), g.gemm(h, &wh, &bh))
        };
        let (ir, hr) = gate(0, "r");
        let (iz, hz) = gate(1, "z");
        let (in_, hn) = gate(2, "n");
        let r = g.op("Add", &[&ir, &hr]);
        let r = g.op("Sigmoid", &[&r]);
        let z = g.op("Add", &[&iz, &hz]);
        let z = g.op("Sigmoid", &[&z]);
        let rn = g.op("Mul", &[&r, &hn]);
        let n = g.op("Add", &[&in_, &rn]);
        let n = g.op("Tanh", &[&n]);
        let one = g.constant(&format!("{stem}_one"), &[], vec![1.0]);
        let keep = g.op("Sub", &[&one, &z]);
        let a = g.op("Mul", &[&keep, &n]);
        let b = g.op("Mul", &[&z, h]);
        g.op("Add", &[&a, &b])
    }
}

impl TanhGaussian {
    /// The deterministic action `tanh(clip(μ))` of [`TanhGaussian::deterministic`] on the mean
    /// `mean` in `g`.
    pub fn onnx_deterministic(&self, g: &mut OnnxGraph, mean: &str) -> String {
        let m = match self.0.mean_clip {
            Some(c) => g.clip(mean, -c, c),
            None => mean.to_string(),
        };
        g.op("Tanh", &[&m])
    }
}

#[cfg(test)]
mod tests;
