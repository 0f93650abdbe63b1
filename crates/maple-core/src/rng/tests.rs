use super::*;

#[test]
fn same_seed_same_stream_and_forks_differ() {
    let mut a = Rng::new(42);
    let mut b = Rng::new(42);
    for _ in 0..100 {
        assert_eq!(a.next_u64(), b.next_u64());
    }
    let mut f1 = a.fork(1);
    let mut f2 = a.fork(2);
    assert_ne!(f1.next_u64(), f2.next_u64());
    let mut c = Rng::new(43);
    assert_ne!(Rng::new(42).next_u64(), c.next_u64());
}

#[test]
fn state_round_trip_continues_the_stream() {
    let mut a = Rng::new(5);
    a.next_u64();
    let mut b = Rng::from_state(a.state());
    assert_eq!(a.next_u64(), b.next_u64());
}

#[test]
fn moments_of_uniform_and_normal() {
    let mut r = Rng::new(1);
    let n = 200_000;
    let (mut su, mut sn, mut sn2) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..n {
        su += r.uniform() as f64;
        let z = r.normal() as f64;
        sn += z;
        sn2 += z * z;
    }
    let n = n as f64;
    assert!((su / n - 0.5).abs() < 0.005);
    assert!((sn / n).abs() < 0.01);
    assert!((sn2 / n - 1.0).abs() < 0.01);
}

#[test]
fn below_is_in_range_and_covers() {
    let mut r = Rng::new(9);
    let mut seen = [0usize; 7];
    for _ in 0..7000 {
        seen[r.below(7)] += 1;
    }
    assert!(seen.iter().all(|&c| c > 800 && c < 1200), "{seen:?}");
}

#[test]
fn truncated_normal_is_bounded() {
    let mut r = Rng::new(3);
    for _ in 0..10_000 {
        assert!(r.truncated_normal(0.5).abs() <= 1.0);
    }
}

#[test]
fn categorical_follows_weights() {
    let mut r = Rng::new(11);
    let w = [0.0, 1.0, 3.0];
    let mut c = [0usize; 3];
    for _ in 0..40_000 {
        c[r.categorical(&w)] += 1;
    }
    assert_eq!(c[0], 0);
    let frac = c[2] as f64 / 40_000.0;
    assert!((frac - 0.75).abs() < 0.01, "{frac}");
}
