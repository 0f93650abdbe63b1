//! A minimal reader and evaluator of the ONNX `ModelProto` bytes [`super::Td3Bc::onnx_policy`]
//! writes (test only): decodes the nodes and initialisers and runs the few operators the graph
//! uses (`Sub`, `Div` against a `[S]` row, `Gemm` with `transB = 1`, `Relu`, `Tanh`,
//! `Identity`), in `f64`, so the exported graph can be compared with the engine numerically.

use std::collections::HashMap;

/// One protobuf field: its number and either a varint or a length-delimited payload.
enum Field<'a> {
    Varint(u32, u64),
    Bytes(u32, &'a [u8]),
}

fn varint(buf: &[u8], at: &mut usize) -> u64 {
    let (mut v, mut shift) = (0u64, 0);
    loop {
        let b = buf[*at];
        *at += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return v;
        }
        shift += 7;
    }
}

/// The fields of one message, in order (the writer uses wire types 0 and 2 only).
fn fields(buf: &[u8]) -> Vec<Field<'_>> {
    let (mut at, mut out) = (0, Vec::new());
    while at < buf.len() {
        let key = varint(buf, &mut at);
        let (num, wire) = ((key >> 3) as u32, key & 7);
        match wire {
            0 => out.push(Field::Varint(num, varint(buf, &mut at))),
            2 => {
                let len = varint(buf, &mut at) as usize;
                out.push(Field::Bytes(num, &buf[at..at + len]));
                at += len;
            }
            w => panic!("wire type {w} not written by OnnxGraph"),
        }
    }
    out
}

fn text(b: &[u8]) -> String {
    String::from_utf8(b.to_vec()).unwrap()
}

struct Node {
    op: String,
    inputs: Vec<String>,
    output: String,
    trans_b: bool,
}

fn node(buf: &[u8]) -> Node {
    let mut n = Node { op: String::new(), inputs: vec![], output: String::new(), trans_b: false };
    for f in fields(buf) {
        match f {
            Field::Bytes(1, b) => n.inputs.push(text(b)),
            Field::Bytes(2, b) => n.output = text(b),
            Field::Bytes(4, b) => n.op = text(b),
            Field::Bytes(5, attr) => {
                let mut name = String::new();
                let mut value = 0;
                for a in fields(attr) {
                    match a {
                        Field::Bytes(1, b) => name = text(b),
                        Field::Varint(3, v) => value = v,
                        _ => {}
                    }
                }
                n.trans_b |= name == "transB" && value == 1;
            }
            _ => {}
        }
    }
    n
}

/// An initialiser's name and values (`raw_data`, little-endian `f32`).
fn initializer(buf: &[u8]) -> (String, Vec<f64>) {
    let (mut name, mut data) = (String::new(), Vec::new());
    for f in fields(buf) {
        match f {
            Field::Bytes(8, b) => name = text(b),
            Field::Bytes(9, b) => {
                data = b
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
                    .collect()
            }
            _ => {}
        }
    }
    (name, data)
}

/// Runs the model `bytes` on `x[n, width]` fed as `input`; returns the value named `output`
/// (row-major, `n` rows).
pub(super) fn run(bytes: &[u8], input: &str, x: &[f32], n: usize, output: &str) -> Vec<f64> {
    let graph = fields(bytes)
        .into_iter()
        .find_map(|f| if let Field::Bytes(7, g) = f { Some(g) } else { None })
        .expect("ModelProto without a graph");
    let mut vals: HashMap<String, Vec<f64>> = HashMap::new();
    let mut nodes = Vec::new();
    for f in fields(graph) {
        match f {
            Field::Bytes(1, b) => nodes.push(node(b)),
            Field::Bytes(5, b) => {
                let (name, data) = initializer(b);
                vals.insert(name, data);
            }
            _ => {}
        }
    }
    vals.insert(input.into(), x.iter().map(|&v| v as f64).collect());
    for nd in &nodes {
        let arg = |i: usize| vals[&nd.inputs[i]].clone();
        let y = match nd.op.as_str() {
            "Sub" | "Div" => {
                let (a, b) = (arg(0), arg(1));
                let w = b.len();
                let f = |i: usize, v: f64| if nd.op == "Sub" { v - b[i % w] } else { v / b[i % w] };
                a.iter().enumerate().map(|(i, &v)| f(i, v)).collect()
            }
            "Gemm" => {
                assert!(nd.trans_b, "the graphs use Gemm with transB = 1");
                let (x, w, b) = (arg(0), arg(1), arg(2));
                let (out, inp) = (b.len(), w.len() / b.len());
                let mut y = vec![0.0; n * out];
                for r in 0..n {
                    for o in 0..out {
                        let dot: f64 = (0..inp).map(|k| x[r * inp + k] * w[o * inp + k]).sum();
                        y[r * out + o] = dot + b[o];
                    }
                }
                y
            }
            "Relu" => arg(0).iter().map(|v| v.max(0.0)).collect(),
            "Tanh" => arg(0).iter().map(|v| v.tanh()).collect(),
            "Identity" => arg(0),
            op => panic!("operator {op} not expected in the TD3+BC policy graph"),
        };
        vals.insert(nd.output.clone(), y);
    }
    vals.remove(output).expect("no such output")
}
