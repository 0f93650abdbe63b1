//! Steady-state fitting allocates nothing: between two optimiser steps of an epoch (gather,
//! forward, loss, backward, Adam for every member, the shared-bound update) there is no heap
//! allocation outside `gemm`'s own packing buffers (counted separately through
//! `maple_nn::inside_gemm`, as the engine's audit does). A wrapping global allocator counts; this
//! file holds a single test, run inside a 1-thread rayon pool whose worker is the audited thread.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use maple_core::Rng;
use maple_data::Transitions;
use maple_dynamics::{DynamicsConfig, FitObserver, TrainingData, fit};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static GEMM_ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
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

/// Records the engine-allocation count at every step.
struct Audit(Vec<(usize, usize)>);
impl FitObserver for Audit {
    fn on_step(&mut self, epoch: usize, _step: usize) -> bool {
        if epoch == 0 {
            let n = ALLOCS.load(Ordering::Relaxed);
            // Capacity reserved up front: the push itself does not allocate.
            self.0.push((n, GEMM_ALLOCS.load(Ordering::Relaxed)));
        }
        true
    }
}

#[test]
fn steady_state_fitting_steps_allocate_nothing() {
    let n = 3000;
    let mut rng = Rng::new(0);
    let obs: Vec<f32> = (0..n * 3).map(|_| rng.normal()).collect();
    let t = Transitions {
        obs_dim: 3,
        act_dim: 2,
        next_observations: obs.iter().map(|o| 0.9 * o).collect(),
        observations: obs,
        actions: (0..n * 2).map(|_| rng.normal()).collect(),
        rewards: (0..n).map(|_| rng.normal()).collect(),
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    };
    let data = TrainingData::from_transitions(&t, false).unwrap();
    let cfg = DynamicsConfig {
        members: 4,
        elites: 2,
        hidden_units: 32,
        hidden_layers: 2,
        hidden_decay: vec![2.5e-5, 5e-5],
        batch_size: 64,
        max_epochs: Some(1),
        ..DynamicsConfig::default()
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut audit = Audit(Vec::with_capacity(1000));
    pool.install(|| {
        AUDITED.with(|a| a.set(true));
        fit(&data, &cfg, &mut audit).unwrap();
        AUDITED.with(|a| a.set(false));
    });
    let marks = &audit.0;
    assert!(marks.len() > 20, "{} steps", marks.len());
    // Between consecutive steps after the first: no allocation outside gemm.
    let engine: Vec<usize> = marks.windows(2).skip(1).map(|w| w[1].0 - w[0].0).collect();
    let gemm: usize = marks.last().unwrap().1 - marks[1].1;
    eprintln!(
        "allocations per step outside gemm: {:?}…; inside gemm over {} steps: {gemm}",
        &engine[..5],
        engine.len()
    );
    assert!(engine.iter().all(|&a| a == 0), "allocations per step: {engine:?}");
}
