//! Central finite differences, to check every analytic backward pass.

/// Result of [`check_gradient`].
#[derive(Clone, Debug, PartialEq)]
pub struct GradCheck {
    /// `(analytic, numeric)` per compared coordinate, in order.
    pub pairs: Vec<(f64, f64)>,
    /// Largest `|analytic − numeric|`.
    pub max_abs_err: f64,
    /// Largest `|analytic − numeric| / max(|analytic|, |numeric|, floor)`.
    pub max_rel_err: f64,
    /// Index where the relative error peaks.
    pub worst: usize,
    /// Number of coordinates compared.
    pub checked: usize,
}

impl GradCheck {
    /// Whether every coordinate satisfies `|a − n| ≤ atol + rtol·max(|a|, |n|)`.
    pub fn passes(&self, atol: f64, rtol: f64) -> bool {
        self.pairs.iter().all(|&(a, n)| (a - n).abs() <= atol + rtol * a.abs().max(n.abs()))
    }
}

/// Compares `analytic[i]` with a central-difference estimate of `∂L/∂x_i` for each `i` (all of
/// `x`, or the indices in `only`), restoring `x` afterwards.
///
/// The estimate is Richardson-extrapolated, `(4·D(h/2) − D(h)) / 3` with
/// `D(h) = (L(x + h e_i) − L(x − h e_i)) / (x_i⁺ − x_i⁻)`, which cancels the `O(h²)` truncation
/// error; so `h` can be large enough (1e-2 … 3e-2) that the f32 rounding of the forward pass is
/// negligible. Steps are measured after rounding to `f32` so each denominator is exact. `floor`
/// stops relative errors of tiny gradients from dominating. Keep `h` below the distance to any
/// kink (relu) in the function.
pub fn check_gradient(
    x: &mut [f32],
    analytic: &[f32],
    mut loss: impl FnMut(&[f32]) -> f64,
    h: f32,
    only: Option<&[usize]>,
    floor: f64,
) -> GradCheck {
    let all: Vec<usize>;
    let idx: &[usize] = match only {
        Some(i) => i,
        None => {
            all = (0..x.len()).collect();
            &all
        }
    };
    let mut out = GradCheck {
        pairs: Vec::with_capacity(idx.len()),
        max_abs_err: 0.0,
        max_rel_err: 0.0,
        worst: 0,
        checked: 0,
    };
    for &i in idx {
        let orig = x[i];
        let mut central = |step: f32, x: &mut [f32]| {
            let hp = orig + step;
            let hm = orig - step;
            x[i] = hp;
            let lp = loss(x);
            x[i] = hm;
            let lm = loss(x);
            x[i] = orig;
            (lp - lm) / (hp as f64 - hm as f64)
        };
        let d1 = central(h, x);
        let d2 = central(h / 2.0, x);
        let num = (4.0 * d2 - d1) / 3.0;
        let a = analytic[i] as f64;
        let abs = (a - num).abs();
        let rel = abs / a.abs().max(num.abs()).max(floor);
        out.max_abs_err = out.max_abs_err.max(abs);
        if rel > out.max_rel_err {
            out.max_rel_err = rel;
            out.worst = i;
        }
        out.checked += 1;
        out.pairs.push((a, num));
    }
    out
}
