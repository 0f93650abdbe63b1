//! Central finite differences, to check every analytic backward pass.

/// Result of [`check_gradient`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GradCheck {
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
    /// Whether every coordinate satisfied `|a − n| ≤ atol + rtol·max(|a|, |n|)`.
    pub fn passes(&self, atol: f64, rtol: f64) -> bool {
        self.max_rel_err <= rtol || self.max_abs_err <= atol
    }
}

/// Compares `analytic[i]` with `(L(x + h e_i) − L(x − h e_i)) / (x_i⁺ − x_i⁻)` for each `i`
/// (all of `x`, or the indices in `only`), restoring `x` afterwards. The step is measured after
/// rounding to `f32` so the denominator is exact. `floor` stops relative errors of tiny
/// gradients from dominating.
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
    let mut out = GradCheck { max_abs_err: 0.0, max_rel_err: 0.0, worst: 0, checked: 0 };
    for &i in idx {
        let orig = x[i];
        let hp = orig + h;
        let hm = orig - h;
        x[i] = hp;
        let lp = loss(x);
        x[i] = hm;
        let lm = loss(x);
        x[i] = orig;
        let num = (lp - lm) / (hp as f64 - hm as f64);
        let a = analytic[i] as f64;
        let abs = (a - num).abs();
        let rel = abs / a.abs().max(num.abs()).max(floor);
        out.max_abs_err = out.max_abs_err.max(abs);
        if rel > out.max_rel_err {
            out.max_rel_err = rel;
            out.worst = i;
        }
        out.checked += 1;
    }
    out
}
