//! Row-major single-precision matrix products through the `gemm` crate (runtime-dispatched AVX2 /
//! AVX-512 kernels).
//!
//! Parallelism: a product runs on the rayon pool only when it is large (at least
//! [`PAR_MIN_MACS`] multiply-adds) and the caller is not already a rayon task (coarse
//! parallelism across members or critics comes first). `gemm` splits the *output* between
//! threads, never the inner dimension, so each output element is the same sequence of
//! operations whatever the thread count: results stay bitwise identical.

/// Whether an operand is used as stored or transposed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trans {
    /// Use as stored.
    N,
    /// Use transposed.
    T,
}

thread_local! {
    static IN_GEMM: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether the calling thread is inside a `gemm` call right now. `gemm` allocates its packing
/// buffers on every call (2–3 small allocations); the allocation audit test uses this to tell
/// those apart from the engine's own, which must be zero in steady state.
#[doc(hidden)]
pub fn inside_gemm() -> bool {
    IN_GEMM.with(|f| f.get())
}

/// Products with fewer multiply-adds than this run single-threaded (below it, thread start-up
/// costs more than it saves; measured on 2 cores).
pub const PAR_MIN_MACS: usize = 1 << 22;

fn parallelism(m: usize, k: usize, n: usize) -> gemm::Parallelism {
    #[cfg(test)]
    if FORCE_SERIAL.with(|f| f.get()) {
        return gemm::Parallelism::None;
    }
    let threads = rayon::current_num_threads();
    if threads > 1 && m * k * n >= PAR_MIN_MACS && rayon::current_thread_index().is_none() {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    }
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
    IN_GEMM.with(|f| f.set(true));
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
            parallelism(m, k, n),
        );
    }
    IN_GEMM.with(|f| f.set(false));
}

#[cfg(test)]
thread_local! {
    static FORCE_SERIAL: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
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
mod tests;
