//! A trained run's deterministic policy as an ONNX model ([`policy_onnx`]), for deployment
//! outside this project (onnxruntime from Python or C++, or any ONNX runtime).
//!
//! MAPLE's policy is **stateful**: the model is one step, inputs `observation [batch, S]`,
//! `prev_action [batch, A]`, `hidden [batch, H]` (and `prev_reward [batch, 1]` for extractors
//! that read the previous reward: `varibad`) and outputs `action`, `next_hidden` and
//! `context`; the caller keeps `hidden`, `prev_action` (and `prev_reward`) per environment,
//! zeros at each episode's start (exactly what `maple eval` does). The metadata's `inputs`
//! lists the graph's inputs. The SAC baselines' model is `observation →
//! action`. The batch dimension is symbolic (`batch`). Operator set: the default domain at
//! [`maple_nn::onnx::OPSET`]. The model's `metadata_props` name the task, the algorithm, the
//! dimensions, the opset, the recurrent state's width and a hash of the run's `config.toml`
//! (`config_hash`: the same settings give the same hash).

use maple_core::tensor_file::Digest;

use crate::eval::{Agent, EvalError};
use crate::run::RunInfo;

/// An exported policy: the `ModelProto` bytes and the metadata written into them.
#[derive(Clone, Debug)]
pub struct OnnxExport {
    /// The model file's bytes.
    pub model: Vec<u8>,
    /// `(key, value)` pairs of the model's `metadata_props`, in file order.
    pub metadata: Vec<(String, String)>,
}

/// The hash of a run's `config.toml` text recorded as `config_hash` (16 hex digits).
pub fn config_hash(config_text: &str) -> String {
    let mut d = Digest::new();
    d.update(config_text.as_bytes());
    format!("{:016x}", d.finish())
}

/// The ONNX model of the run in `info.dir` (its inference checkpoint, loaded as `agent`).
pub fn policy_onnx(info: &RunInfo, agent: &Agent) -> Result<OnnxExport, EvalError> {
    let path = info.dir.join(crate::run::dir::CONFIG_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| EvalError::Config { path: path.clone(), why: e.to_string() })?;
    let (graph, hidden) = match agent {
        Agent::Context(a) => (a.onnx_policy_step(), a.config().rnn_hidden),
        Agent::Plain(a) => (a.onnx_policy(), 0),
    };
    let (s, a) = agent.policy().dims();
    let inputs = graph.input_names().join(",");
    let outputs = graph.output_names().join(",");
    let metadata: Vec<(String, String)> = [
        ("task", info.task.name().to_string()),
        ("algo", info.algo.name().to_string()),
        ("obs_dim", s.to_string()),
        ("act_dim", a.to_string()),
        ("hidden_dim", hidden.to_string()),
        ("inputs", inputs),
        ("outputs", outputs),
        ("opset", maple_nn::onnx::OPSET.to_string()),
        ("config_hash", config_hash(&text)),
        ("updates", agent.updates().to_string()),
        ("dataset", info.dataset.clone()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let name = format!("{}_{}_policy", info.algo.name(), info.task.name());
    let model = graph.to_model(&name, ("maple-rs", env!("CARGO_PKG_VERSION")), &metadata);
    Ok(OnnxExport { model, metadata })
}
