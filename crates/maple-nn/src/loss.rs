//! Losses with their gradients. (The dynamics ensemble's Gaussian loss and its log-variance
//! soft clamp are `maple-dynamics`'s own, fused into its training pass.)
//!
//! Every function returns the loss and writes the gradient with respect to its inputs, so a
//! caller can scale and chain it explicitly.

/// Mean squared error `Σ m (p − t)² / Σ m` over elements, with an optional 0/1 mask (`None` =
/// all elements). Writes `∂loss/∂p` into `dpred`. Returns 0 (and zero gradient) for an empty mask.
pub fn mse(pred: &[f32], target: &[f32], mask: Option<&[f32]>, dpred: &mut [f32]) -> f32 {
    let n: f64 = match mask {
        Some(m) => m.iter().map(|&x| x as f64).sum(),
        None => pred.len() as f64,
    };
    if n == 0.0 {
        dpred.fill(0.0);
        return 0.0;
    }
    let mut s = 0.0f64;
    for i in 0..pred.len() {
        let m = mask.map_or(1.0, |m| m[i]);
        let d = pred[i] - target[i];
        s += (m * d * d) as f64;
        dpred[i] = (2.0 * m as f64 * d as f64 / n) as f32;
    }
    (s / n) as f32
}
