//! Pieces of the agents' training-state files ([`maple_core::tensor_file`]): parameter arenas,
//! Adam optimisers and configurations, written and read under a name prefix.

use maple_core::tensor_file::{TensorFile, TensorFileError, TensorFileWriter};
use maple_nn::{Adam, AdamConfig, AdamState, ParamArena};

/// Every tensor of `arena` as `{prefix}{name}`, borrowed.
pub(crate) fn put_arena<'a>(w: &mut TensorFileWriter<'a>, prefix: &str, arena: &'a ParamArena) {
    for e in arena.entries() {
        w.tensor(format!("{prefix}{}", e.name), &e.shape, arena.view(e.slot));
    }
}

/// Reads every tensor of `arena` from `{prefix}{name}`; all must be present with the arena's
/// shapes (checked before anything is overwritten).
pub(crate) fn get_arena(
    f: &mut TensorFile,
    prefix: &str,
    arena: &mut ParamArena,
) -> Result<(), TensorFileError> {
    let entries = arena.entries().to_vec();
    for e in &entries {
        f.check(&format!("{prefix}{}", e.name), &e.shape)?;
    }
    for e in &entries {
        f.read_into(&format!("{prefix}{}", e.name), &e.shape, arena.view_mut(e.slot))?;
    }
    Ok(())
}

/// An optimiser's whole state: `{prefix}m`, `{prefix}v` (`[n]`), `{prefix}hyper` (`[5]`: lr,
/// β₁, β₂, ε, weight decay, exactly), metadata `{prefix}decoupled` and `{prefix}t`.
pub(crate) fn put_adam<'a>(w: &mut TensorFileWriter<'a>, prefix: &str, opt: &'a Adam) {
    let c = opt.cfg;
    w.tensor(format!("{prefix}m"), &[opt.m.len()], &opt.m)
        .tensor(format!("{prefix}v"), &[opt.v.len()], &opt.v)
        .tensor_owned(
            format!("{prefix}hyper"),
            &[5],
            vec![c.lr, c.beta1, c.beta2, c.eps, c.weight_decay],
        )
        .meta(format!("{prefix}decoupled"), c.decoupled.to_string())
        .meta(format!("{prefix}t"), opt.t.to_string());
}

/// Restores what [`put_adam`] wrote into `opt` (whose length must match).
pub(crate) fn get_adam(
    f: &mut TensorFile,
    prefix: &str,
    opt: &mut Adam,
) -> Result<(), TensorFileError> {
    let n = opt.len();
    let (mut m, mut v, mut h) = (vec![0.0; n], vec![0.0; n], [0.0f32; 5]);
    f.read_into(&format!("{prefix}m"), &[n], &mut m)?;
    f.read_into(&format!("{prefix}v"), &[n], &mut v)?;
    f.read_into(&format!("{prefix}hyper"), &[5], &mut h)?;
    let cfg = AdamConfig {
        lr: h[0],
        beta1: h[1],
        beta2: h[2],
        eps: h[3],
        weight_decay: h[4],
        decoupled: f.parse(&format!("{prefix}decoupled"))?,
    };
    let t = f.parse(&format!("{prefix}t"))?;
    opt.set_state(AdamState { cfg, m, v, t }).map_err(|e| f.error(format!("{prefix}: {e}")))
}

/// A configuration as JSON metadata under `key`.
pub(crate) fn put_config<T: serde::Serialize>(
    w: &mut TensorFileWriter<'_>,
    key: &str,
    cfg: &T,
) -> Result<(), serde_json::Error> {
    w.meta(key, serde_json::to_string(cfg)?);
    Ok(())
}

/// Parses the JSON configuration under `key` and checks that every value it stores reads back
/// exactly (so every float came back bit for bit: a resumed run must use exactly the saved
/// values). Fields the stored text lacks — settings added after it was written — take their
/// serde defaults.
pub(crate) fn get_config<T: serde::Serialize + serde::de::DeserializeOwned>(
    f: &TensorFile,
    key: &str,
) -> Result<T, TensorFileError> {
    let json = f.meta(key)?;
    let cfg: T = serde_json::from_str(json).map_err(|e| f.error(format!("metadata {key}: {e}")))?;
    // Through the text, so an f32 compares as the shortest decimal it prints as (`0.0003`),
    // the form it was stored in, not as its widened f64.
    let again = serde_json::to_string(&cfg)
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t))
        .map_err(|e| f.error(format!("{key}: {e}")))?;
    let stored: serde_json::Value =
        serde_json::from_str(json).map_err(|e| f.error(format!("metadata {key}: {e}")))?;
    if !reads_back(&stored, &again) {
        return Err(f.error(format!(
            "metadata {key} does not read back exactly (stored {json}, read {again})"
        )));
    }
    Ok(cfg)
}

/// Whether every value of `stored` is in `again` unchanged (objects key by key, recursively;
/// keys only in `again` are new fields at their defaults).
fn reads_back(stored: &serde_json::Value, again: &serde_json::Value) -> bool {
    match (stored, again) {
        (serde_json::Value::Object(s), serde_json::Value::Object(a)) => {
            s.iter().all(|(k, v)| a.get(k).is_some_and(|x| reads_back(v, x)))
        }
        _ => stored == again,
    }
}

/// The config an inference checkpoint carries as JSON metadata under `key`; the error says
/// what is wrong with the checkpoint at `path` (no such metadata, or JSON of another shape).
pub(crate) fn checkpoint_config<T: serde::de::DeserializeOwned>(
    ck: &maple_nn::Checkpoint,
    key: &str,
    path: &std::path::Path,
) -> Result<T, String> {
    let json =
        ck.metadata.get(key).ok_or_else(|| format!("{} has no {key} metadata", path.display()))?;
    serde_json::from_str(json).map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests;
