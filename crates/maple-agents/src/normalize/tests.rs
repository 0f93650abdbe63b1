use super::*;

#[test]
fn mean_and_population_std_known_answer() {
    // Rows (1, 10), (3, 10), (5, 16).
    // Column 0: μ = 9/3 = 3; deviations −2, 0, 2; population variance (4 + 0 + 4)/3 = 8/3,
    // std = √(8/3) = 1.6329932 (the sample std, divisor 2, would be 2).
    // Column 1: μ = 36/3 = 12; deviations −2, −2, 4; variance (4 + 4 + 16)/3 = 8, std = 2.8284271.
    let obs = [1.0, 10.0, 3.0, 10.0, 5.0, 16.0];
    let n = ObsNormalizer::from_observations(&obs, 2, 1e-3);
    assert_eq!(n.mean, vec![3.0, 12.0]);
    let want_std = [(8.0f64 / 3.0).sqrt() + 1e-3, 8.0f64.sqrt() + 1e-3];
    for (got, want) in n.std.iter().zip(want_std) {
        assert!((*got as f64 - want).abs() < 1e-6, "std {got}, want {want}");
    }
    // (5 − 3)/1.6339932 = 1.2239951; (10 − 12)/2.8294271 = −0.7068566.
    let mut out = [0.0; 2];
    n.apply(&[5.0, 10.0], &mut out);
    assert!((out[0] - 1.223_995_1).abs() < 1e-5, "{out:?}");
    assert!((out[1] + 0.706_856_6).abs() < 1e-5, "{out:?}");
}

#[test]
fn statistics_accumulate_in_f64() {
    // 10 000 rows of 1e4 + (0 or 1): a float32 running sum would lose the offset's low bits;
    // the exact mean is 10000.5 and the population std 0.5.
    let obs: Vec<f32> = (0..10_000).map(|i| 1e4 + (i % 2) as f32).collect();
    let n = ObsNormalizer::from_observations(&obs, 1, 0.0);
    assert_eq!(n.mean, vec![10_000.5]);
    assert_eq!(n.std, vec![0.5]);
}

#[test]
fn identity_and_empty_data_pass_observations_unchanged() {
    let id = ObsNormalizer::identity(3);
    assert_eq!(ObsNormalizer::from_observations(&[], 3, 1e-3), id);
    let x = [0.25, -7.0, 3.5, 1.0, 2.0, 3.0];
    let mut out = [0.0; 6];
    id.apply(&x, &mut out);
    assert_eq!(out, x);
    assert!(id.check(3).is_ok());
}

#[test]
fn check_names_what_does_not_fit() {
    let id = ObsNormalizer::identity(2);
    assert!(id.check(3).unwrap_err().contains("observations 3"));
    let zero = ObsNormalizer { mean: vec![0.0; 2], std: vec![1.0, 0.0] };
    assert!(zero.check(2).unwrap_err().contains("std[1]"));
    let nan = ObsNormalizer { mean: vec![f32::NAN, 0.0], std: vec![1.0; 2] };
    assert!(nan.check(2).unwrap_err().contains("mean[0]"));
}
