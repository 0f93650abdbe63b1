use super::*;

fn hopper(h: f32, theta: f32) -> Vec<f32> {
    let mut s = vec![0.0; 11];
    s[0] = h;
    s[1] = theta;
    s
}

fn walker(h: f32, theta: f32) -> Vec<f32> {
    let mut s = vec![0.0; 17];
    s[0] = h;
    s[1] = theta;
    s
}

#[test]
fn hopper_height_and_angle_boundaries_are_strict() {
    for v in Variant::ALL {
        assert!(alive(Task::Hopper, v, &hopper(0.7001, 0.0)));
        assert!(!alive(Task::Hopper, v, &hopper(0.7, 0.0)), "{v:?}");
        assert!(alive(Task::Hopper, v, &hopper(1.2, 0.1999)));
        assert!(!alive(Task::Hopper, v, &hopper(1.2, 0.2)));
        assert!(!alive(Task::Hopper, v, &hopper(1.2, -0.2)));
        assert!(alive(Task::Hopper, v, &hopper(1.2, -0.1999)));
    }
}

#[test]
fn hopper_upper_bound_only_and_variant_differences() {
    // A huge negative velocity passes MOPO and MAPLE (one-sided bug) but not polixir.
    let mut s = hopper(1.2, 0.0);
    s[7] = -150.0;
    assert!(alive(Task::Hopper, Variant::Mopo, &s));
    assert!(alive(Task::Hopper, Variant::MapleOfficial, &s));
    assert!(!alive(Task::Hopper, Variant::Polixir, &s));
    assert!(!alive(Task::Hopper, Variant::Paper, &s));
    // −100 exactly is outside the paper's open range too; −99.99 is inside.
    s[7] = -100.0;
    assert!(!alive(Task::Hopper, Variant::Paper, &s));
    s[7] = -99.99;
    assert!(alive(Task::Hopper, Variant::Paper, &s));
    // 100 exactly fails everywhere ("< 100").
    s[7] = 100.0;
    for v in Variant::ALL {
        assert!(!alive(Task::Hopper, v, &s));
    }
    s[7] = 99.99;
    for v in Variant::ALL {
        assert!(alive(Task::Hopper, v, &s));
    }
    // Height ≥ 100: MOPO ignores dim 0 in the bound (only h > 0.7), MAPLE includes it.
    let s = hopper(150.0, 0.0);
    assert!(alive(Task::Hopper, Variant::Mopo, &s));
    assert!(!alive(Task::Hopper, Variant::MapleOfficial, &s));
    assert!(!alive(Task::Hopper, Variant::Polixir, &s));
    assert!(!alive(Task::Hopper, Variant::Paper, &s));
}

/// On Hopper the paper's rule accepts exactly what polixir's accepts.
#[test]
fn hopper_paper_equals_polixir() {
    let mut rng = maple_core::Rng::new(4);
    for _ in 0..20_000 {
        let s: Vec<f32> = (0..11).map(|_| 260.0 * (rng.uniform() - 0.5)).collect();
        let mut t = s.clone();
        t[0] = 0.7 + rng.uniform();
        t[1] = 0.4 * (rng.uniform() - 0.5);
        for x in [&s, &t] {
            assert_eq!(
                alive(Task::Hopper, Variant::Paper, x),
                alive(Task::Hopper, Variant::Polixir, x)
            );
        }
    }
}

#[test]
fn hopper_non_finite_terminates() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut s = hopper(1.2, 0.0);
        s[5] = bad;
        for v in Variant::ALL {
            assert!(terminated(Task::Hopper, v, &s), "{v:?} {bad}");
        }
    }
}

#[test]
fn walker_boundaries() {
    for v in Variant::ALL {
        assert!(alive(Task::Walker2d, v, &walker(0.8001, 0.0)));
        assert!(!alive(Task::Walker2d, v, &walker(0.8, 0.0)));
        assert!(alive(Task::Walker2d, v, &walker(1.9999, 0.0)));
        assert!(!alive(Task::Walker2d, v, &walker(2.0, 0.0)));
        assert!(!alive(Task::Walker2d, v, &walker(1.2, 1.0)));
        assert!(!alive(Task::Walker2d, v, &walker(1.2, -1.0)));
        assert!(alive(Task::Walker2d, v, &walker(1.2, -0.9999)));
    }
    let mut s = walker(1.2, 0.0);
    s[10] = -100.0;
    assert!(alive(Task::Walker2d, Variant::Mopo, &s));
    assert!(!alive(Task::Walker2d, Variant::MapleOfficial, &s));
    assert!(!alive(Task::Walker2d, Variant::Polixir, &s));
    s[10] = -99.99;
    assert!(alive(Task::Walker2d, Variant::MapleOfficial, &s));
}

#[test]
fn cheetah_bounds() {
    let mut s = vec![0.0f32; 17];
    for v in Variant::ALL {
        assert!(alive(Task::HalfCheetah, v, &s));
    }
    for x in [100.0, -100.0, f32::INFINITY] {
        s[3] = x;
        assert!(alive(Task::HalfCheetah, Variant::Mopo, &s));
        assert!(!alive(Task::HalfCheetah, Variant::MapleOfficial, &s));
        assert!(!alive(Task::HalfCheetah, Variant::Polixir, &s));
        assert!(!alive(Task::HalfCheetah, Variant::Paper, &s));
    }
    s[3] = 99.99;
    assert!(alive(Task::HalfCheetah, Variant::MapleOfficial, &s));
    assert!(alive(Task::HalfCheetah, Variant::Paper, &s));
    s[3] = -99.99;
    assert!(alive(Task::HalfCheetah, Variant::Polixir, &s));
    // NaN: the references' `all(s′ > −100) ∧ all(s′ < 100)` is false, so it terminates in
    // every variant but MOPO's (which never terminates HalfCheetah).
    s[3] = f32::NAN;
    for v in [Variant::MapleOfficial, Variant::Polixir, Variant::Paper] {
        assert!(!alive(Task::HalfCheetah, v, &s), "{v:?} keeps a NaN alive");
    }
    assert!(alive(Task::HalfCheetah, Variant::Mopo, &s));
    let mut w = vec![0.0f32; 17];
    w[0] = 1.25;
    w[5] = f32::NAN;
    assert!(!alive(Task::Walker2d, Variant::Paper, &w));
}

#[test]
fn batch_matches_single() {
    let rows = [hopper(1.2, 0.0), hopper(0.5, 0.0), hopper(1.2, 0.3)];
    let flat: Vec<f32> = rows.concat();
    let mut done = vec![false; 3];
    terminated_batch(Task::Hopper, Variant::MapleOfficial, &flat, 11, &mut done);
    assert_eq!(done, vec![false, true, true]);
}
