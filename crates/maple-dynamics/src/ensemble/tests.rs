use super::*;

/// Two members, two rows, `1 + S = 3` outputs; member k row r: μ = 10k + r + (0, 1, 2)
/// (exact in f32),
/// log-variance `2·ln 2` (σ = 2).
fn prediction() -> Prediction {
    let (k, n, o) = (2, 2, 3);
    let mean = (0..k * n * o)
        .map(|i| {
            let (m, r, j) = (i / (n * o), (i / o) % n, i % o);
            10.0 * m as f32 + r as f32 + j as f32
        })
        .collect();
    Prediction {
        members: k,
        rows: n,
        out_dim: o,
        mean,
        logvar: vec![2.0 * 2f32.ln(); k * n * o],
        ..Prediction::default()
    }
}

#[test]
fn means_are_the_chosen_members_and_samples_add_their_noise_in_row_order() {
    let p = prediction();
    let (mut r, mut s) = (vec![0.0; 2], vec![0.0; 4]);
    p.means(&[1, 0], &mut r, &mut s).unwrap();
    assert_eq!(r, [10.0, 1.0]);
    assert_eq!(s, [11.0, 12.0, 2.0, 3.0]);
    // A sample is the mean plus σ times the stream's normals: reward, then each dimension.
    let (mut rs, mut ss) = (vec![0.0; 2], vec![0.0; 4]);
    p.sample(&[1, 0], &mut Rng::new(5), &mut rs, &mut ss).unwrap();
    let mut g = Rng::new(5);
    let eps: Vec<f32> = (0..6).map(|_| g.normal()).collect();
    let expect = |mu: f32, e: f32| mu + 2f32.ln().exp() * e;
    assert_eq!(rs, [expect(10.0, eps[0]), expect(1.0, eps[3])]);
    assert_eq!(
        ss,
        [expect(11.0, eps[1]), expect(12.0, eps[2]), expect(2.0, eps[4]), expect(3.0, eps[5])]
    );
    // A member past the ensemble is refused by both.
    assert!(p.means(&[2, 0], &mut r, &mut s).is_err());
    assert!(p.sample(&[0, 2], &mut Rng::new(5), &mut rs, &mut ss).is_err());
}
