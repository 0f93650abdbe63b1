use super::*;
use maple_core::Rng;

#[test]
fn parallel_products_are_bitwise_equal_to_serial_ones() {
    let mut rng = Rng::new(1);
    let (m, k, n) = (512, 256, 384);
    assert!(m * k * n >= PAR_MIN_MACS);
    let a: Vec<f32> = (0..m * k).map(|_| rng.normal()).collect();
    let b: Vec<f32> = (0..k * n).map(|_| rng.normal()).collect();
    // Outside any rayon task, with the global pool (one thread per core), a product this large
    // takes the parallel path (on a 1-core machine both paths are serial and trivially equal).
    let mut par = vec![0.0; m * n];
    assert!(rayon::current_thread_index().is_none());
    matmul(&mut par, &a, Trans::N, &b, Trans::T, m, k, n, false);
    let mut ser = vec![0.0; m * n];
    FORCE_SERIAL.with(|f| f.set(true));
    matmul(&mut ser, &a, Trans::N, &b, Trans::T, m, k, n, false);
    FORCE_SERIAL.with(|f| f.set(false));
    assert!(par.iter().zip(&ser).all(|(x, y)| x.to_bits() == y.to_bits()));
}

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
