use super::*;

/// Known answers: {2, 4, 4, 4, 5, 5, 7, 9} has mean 5, population std 2, sample variance
/// 32/7, so the standard error is √(32/7/8) = √(4/7).
#[test]
fn known_answers() {
    let v = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
    assert_eq!(mean_std(&v), (5.0, 2.0));
    let se = standard_error(&v).unwrap();
    assert!((se - (4.0f64 / 7.0).sqrt()).abs() < 1e-15, "{se}");
    assert_eq!(mean_se(&v), (5.0, se));
}

#[test]
fn small_samples() {
    assert!(mean(&[]).is_nan());
    let (m, s) = mean_std(&[]);
    assert!(m.is_nan() && s.is_nan());
    assert_eq!(mean_std(&[3.5]), (3.5, 0.0));
    assert_eq!(standard_error(&[3.5]), None);
    assert_eq!(mean_se(&[3.5]), (3.5, 0.0));
    assert_eq!(standard_error(&[1.0, 3.0]), Some(1.0));
}
