//! Element-wise activation throughput (ns per element), single thread.
use maple_nn::Activation;
use std::time::Instant;

fn main() {
    let n = 1 << 14;
    let mut x: Vec<f32> = (0..n).map(|i| (i as f32 / n as f32) * 8.0 - 4.0).collect();
    for act in [Activation::Relu, Activation::Tanh, Activation::Sigmoid, Activation::Swish] {
        let reps = 3000;
        let t = Instant::now();
        for _ in 0..reps {
            act.forward_inplace(&mut x);
            x.iter_mut().for_each(|v| *v = v.clamp(-4.0, 4.0));
        }
        let s = t.elapsed().as_secs_f64();
        println!("{act:?}: {:.3} ns/element (incl. a clamp pass)", s * 1e9 / (reps * n) as f64);
    }
    let t = Instant::now();
    for _ in 0..3000 {
        exp_slice(&mut x);
        x.iter_mut().for_each(|v| *v = v.clamp(-4.0, 4.0));
    }
    println!(
        "fastmath::exp slice: {:.3} ns/element",
        t.elapsed().as_secs_f64() * 1e9 / (3000 * n) as f64
    );
    let t = Instant::now();
    let mut acc = 0.0f32;
    for &v in &x {
        acc += (v * 0.5).exp();
    }
    println!("std exp: {:.3} ns/element ({acc})", t.elapsed().as_secs_f64() * 1e9 / n as f64);
}

#[allow(dead_code)]
#[inline(never)]
pub fn exp_slice(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = maple_nn::fastmath::exp(*v);
    }
}
