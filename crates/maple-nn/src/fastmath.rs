//! Branch-free `exp`, `sigmoid` and `tanh` that auto-vectorise (the std versions are scalar
//! library calls). `exp` uses Cody–Waite range reduction `x = n·ln2 + r` and the Cephes
//! degree-5 minimax polynomial for `e^r` on `|r| ≤ ln2/2`: relative error ≤ 2e−7 (tested), i.e.
//! within a couple of f32 ulps of `f32::exp`.

const LOG2E: f32 = std::f32::consts::LOG2_E;
/// ln 2 split in a high part with few mantissa bits (exact products) and a low correction.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5 · 2²³: adding and subtracting it rounds an f32 to the nearest integer.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// `e^x`, clamped to the finite f32 range (inputs below −87.3 give ≈1.2e−38, above 88.37 give
/// ≈2.4e38, never inf for finite input); NaN stays NaN.
///
/// Written without float→int casts or branches so that loops over slices compile to SIMD: the
/// integer `n` is read straight out of the bits of `x·log₂e + 1.5·2²³`.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // max/min rather than clamp: clamp keeps NaN, max/min map it to a bound; NaN is restored below.
    #[allow(clippy::manual_clamp)]
    let xc = x.max(-87.336_54).min(88.37);
    let t = xc * LOG2E + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    // t = 1.5·2²³ + n exactly, so its low mantissa bits hold n (two's complement offset).
    let ni = (t.to_bits() as i32).wrapping_sub(ROUND_MAGIC.to_bits() as i32);
    let r = xc - n * LN2_HI - n * LN2_LO;
    let z = r * r;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let er = p * z + r + 1.0;
    // 2^n from its exponent bits; n ∈ [−126, 127] after the clamp.
    let scale = f32::from_bits(((ni + 127) as u32) << 23);
    let y = er * scale;
    if x.is_nan() { f32::NAN } else { y }
}

/// The logistic function `1 / (1 + e^{−x})`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh(x) = 1 − 2 / (e^{2x} + 1)`; absolute error ≤ 2e−7.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

#[cfg(test)]
mod tests;
