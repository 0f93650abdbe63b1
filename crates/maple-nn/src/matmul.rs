//! Row-major single-precision matrix products through the `gemm` crate (runtime-dispatched AVX2 /
//! AVX-512 kernels). Always called single-threaded: parallelism lives one level up, across
//! members, critics and row blocks, where it is coarse and deterministic.

/// Whether an operand is used as stored or transposed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trans {
    /// Use as stored.
    N,
    /// Use transposed.
    T,
}

/// `c[m,n] = (accumulate ? c : 0) + op(a)[m,k] · op(b)[k,n]`, all row-major.
///
/// With `Trans::N` `a` is stored `[m, k]`, with `Trans::T` it is stored `[k, m]`; likewise `b` is
/// `[k, n]` or `[n, k]`.
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    c: &mut [f32],
    a: &[f32],
    ta: Trans,
    b: &[f32],
    tb: Trans,
    m: usize,
    k: usize,
    n: usize,
    accumulate: bool,
) {
    assert!(c.len() >= m * n, "matmul: c has {} < {m}x{n}", c.len());
    assert!(a.len() >= m * k, "matmul: a has {} < {m}x{k}", a.len());
    assert!(b.len() >= k * n, "matmul: b has {} < {k}x{n}", b.len());
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(0.0);
        }
        return;
    }
    let (a_rs, a_cs) = match ta {
        Trans::N => (k as isize, 1isize),
        Trans::T => (1isize, m as isize),
    };
    let (b_rs, b_cs) = match tb {
        Trans::N => (n as isize, 1isize),
        Trans::T => (1isize, k as isize),
    };
    // SAFETY: the asserts above guarantee every index the strides reach is inside the slices;
    // `c` does not alias `a` or `b` (it is a distinct `&mut`).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// The obvious triple loop, kept as the reference that the fast path is tested against.
#[allow(clippy::too_many_arguments)]
pub fn matmul_reference(
    c: &mut [f32],
    a: &[f32],
    ta: Trans,
    b: &[f32],
    tb: Trans,
    m: usize,
    k: usize,
    n: usize,
    accumulate: bool,
) {
    for i in 0..m {
        for j in 0..n {
            let mut s = 0.0f64;
            for l in 0..k {
                let av = match ta {
                    Trans::N => a[i * k + l],
                    Trans::T => a[l * m + i],
                };
                let bv = match tb {
                    Trans::N => b[l * n + j],
                    Trans::T => b[j * k + l],
                };
                s += av as f64 * bv as f64;
            }
            let prev = if accumulate { c[i * n + j] as f64 } else { 0.0 };
            c[i * n + j] = (prev + s) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maple_core::Rng;

    #[test]
    fn matches_reference_for_all_transposes() {
        let mut rng = Rng::new(0);
        for &(m, k, n) in &[(1, 1, 1), (3, 5, 7), (17, 33, 9), (64, 23, 200)] {
            let a: Vec<f32> = (0..m * k).map(|_| rng.normal()).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.normal()).collect();
            let c0: Vec<f32> = (0..m * n).map(|_| rng.normal()).collect();
            for ta in [Trans::N, Trans::T] {
                for tb in [Trans::N, Trans::T] {
                    for acc in [false, true] {
                        let mut c1 = c0.clone();
                        let mut c2 = c0.clone();
                        matmul(&mut c1, &a, ta, &b, tb, m, k, n, acc);
                        matmul_reference(&mut c2, &a, ta, &b, tb, m, k, n, acc);
                        for (x, y) in c1.iter().zip(&c2) {
                            assert!((x - y).abs() < 1e-4 * (1.0 + y.abs()), "{x} vs {y}");
                        }
                    }
                }
            }
        }
    }
}
