//! Steady-state training allocates nothing: after one warm-up step, a full forward, backward and
//! Adam step through every layer kind performs zero heap allocations in engine code (counted by a
//! wrapping global allocator; this file holds a single test so no other test allocates
//! concurrently). The `gemm` crate allocates its packing buffers inside every product; those are
//! counted separately (`maple_nn::inside_gemm`) and reported, not hidden.

use maple_core::Rng;
use maple_nn::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static GEMM_ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only the test's own thread is audited (libtest's main thread allocates now and then).
    static AUDITED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if !AUDITED.with(|a| a.get()) {
        return;
    }
    if maple_nn::inside_gemm() {
        GEMM_ALLOCS.fetch_add(1, Ordering::Relaxed);
    } else {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_training_step_through_every_layer_allocates_nothing() {
    let (b, t, i, h, a) = (64, 5, 7, 16, 3);
    let mut rng = Rng::new(0);
    let mut arena = ParamArena::new();
    let gru = Gru::new(&mut arena, "gru", i, h);
    let mlp = Mlp::new(&mut arena, "mlp", h, &[32, 2 * a], Activation::Relu, Activation::Identity);
    gru.init_torch_default(&mut arena.data, &mut rng);
    mlp.init(&mut arena.data, Init::TorchLinear, &mut rng);
    let mut opt = Adam::new(AdamConfig::torch_adam(1e-3), arena.len());
    let head =
        TanhGaussian(GaussianHeadConfig { log_std_min: -5.0, log_std_max: 2.0, mean_clip: None });
    let mut gc = gru.cache(b, t);
    let mut mc = mlp.cache(b * t);
    let mut hc = GaussianCache::new(b * t, a);
    let x: Vec<f32> = (0..b * t * i).map(|_| rng.normal()).collect();
    let (mut y, mut dy) = (vec![0.0; b * t * h], vec![0.0; b * t * h]);
    let (mut mean, mut ls, mut eps) =
        (vec![0.0; b * t * a], vec![0.0; b * t * a], vec![0.0; b * t * a]);
    let (mut act, mut logp) = (vec![0.0; b * t * a], vec![0.0; b * t]);
    let (mut dm, mut dl, mut dout) =
        (vec![0.0; b * t * a], vec![0.0; b * t * a], vec![0.0; b * t * 2 * a]);
    let dlogp = vec![0.1; b * t];
    let mut step = |arena: &mut ParamArena, rng: &mut Rng| {
        arena.zero_grad();
        let p = &arena.data;
        gru.forward(p, &x, None, None, b, t, &mut y, &mut gc);
        let out = mlp.forward(p, &y, b * t, &mut mc);
        for r in 0..b * t {
            mean[r * a..(r + 1) * a].copy_from_slice(&out[r * 2 * a..r * 2 * a + a]);
            ls[r * a..(r + 1) * a].copy_from_slice(&out[r * 2 * a + a..(r + 1) * 2 * a]);
        }
        rng.fill_normal(&mut eps);
        head.sample(&mean, &ls, &eps, b * t, &mut act, &mut logp, &mut hc);
        head.backward(Some(&act), Some(&dlogp), &hc, &mut dm, &mut dl);
        for r in 0..b * t {
            dout[r * 2 * a..r * 2 * a + a].copy_from_slice(&dm[r * a..(r + 1) * a]);
            dout[r * 2 * a + a..(r + 1) * 2 * a].copy_from_slice(&dl[r * a..(r + 1) * a]);
        }
        let (p, g) = arena.split();
        mlp.backward(p, g, &y, &dout, &mut mc, Some(&mut dy));
        gru.backward(p, g, &x, &dy, None, &mut gc, None, None);
        clip_grad_norm(g, 1.0);
        let ParamArena { data, grad, .. } = arena;
        opt.step(data, grad);
    };
    step(&mut arena, &mut rng);
    AUDITED.with(|a| a.set(true));
    let before = ALLOCS.load(Ordering::Relaxed);
    let gemm_before = GEMM_ALLOCS.load(Ordering::Relaxed);
    for _ in 0..5 {
        step(&mut arena, &mut rng);
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    AUDITED.with(|a| a.set(false));
    let gemm = GEMM_ALLOCS.load(Ordering::Relaxed) - gemm_before;
    eprintln!("gemm's own packing-buffer allocations: {} per step", gemm / 5);
    assert_eq!(after - before, 0, "{} heap allocations in 5 steady-state steps", after - before);
    assert!(arena.data.iter().all(|v| v.is_finite()));
}
