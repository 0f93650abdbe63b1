use super::*;
use crate::arena::ParamArena;
use crate::init::Init;
use maple_core::Rng;

fn tiny() -> (Gru, Mlp, ParamArena) {
    let mut arena = ParamArena::new();
    let gru = Gru::new(&mut arena, "gru", 3, 4);
    let mlp = Mlp::new(&mut arena, "mlp", 4, &[5, 2], Activation::Relu, Activation::Tanh);
    let mut rng = Rng::new(1);
    gru.init_torch_default(&mut arena.data, &mut rng);
    mlp.init(&mut arena.data, Init::TorchLinear, &mut rng);
    (gru, mlp, arena)
}

fn graph() -> OnnxGraph {
    let (gru, mlp, arena) = tiny();
    let mut g = OnnxGraph::new();
    let x = g.input("x", 3, "input");
    let h = g.input("h", 4, "state");
    let h1 = gru.onnx_step(&mut g, &arena.data, &x, &h, "gru");
    let y = mlp.onnx(&mut g, &arena.data, &h1, "mlp", 0..1);
    g.output(&y, "y", 1, "first output column");
    g.output(&h1, "h_next", 4, "");
    g
}

#[test]
fn the_graph_stores_exactly_the_exported_parameters() {
    let (gru, _, _) = tiny();
    let g = graph();
    // GRU: all of W_ih, W_hh, b_ih, b_hh, plus the constant 1; MLP: the first layer whole,
    // the last one's first row only.
    let gru_params = 3 * 4 * 3 + 3 * 4 * 4 + 2 * 3 * 4;
    assert_eq!(gru.w_ih.len + gru.w_hh.len + gru.b_ih.len + gru.b_hh.len, gru_params);
    assert_eq!(g.parameter_count(), gru_params + 1 + (4 * 5 + 5) + (5 + 1));
    // 6 Gemm + 2 Add + 2 Sigmoid + Mul + Add + Tanh + Sub + 2 Mul + Add for the GRU; the MLP
    // 2 Gemm + Relu + Tanh; one Identity per renamed output.
    assert_eq!(g.node_count(), 17 + 4 + 2);
}

#[test]
fn the_model_bytes_are_deterministic_and_carry_the_metadata() {
    let meta = vec![("task".to_string(), "hopper".to_string())];
    let a = graph().to_model("g", ("maple-rs", "0"), &meta);
    let b = graph().to_model("g", ("maple-rs", "0"), &meta);
    assert_eq!(a, b);
    let needle = b"hopper";
    assert!(a.windows(needle.len()).any(|w| w == needle));
    // ModelProto starts with ir_version (field 1, varint).
    assert_eq!(&a[..2], &[0x08, IR_VERSION as u8]);
}
