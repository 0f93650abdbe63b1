use super::*;

#[test]
fn exp_matches_std_to_two_ulps_over_the_range() {
    let mut worst = 0.0f64;
    let mut x = -87.0f32;
    while x < 88.0 {
        let a = exp(x) as f64;
        let b = (x as f64).exp();
        worst = worst.max((a - b).abs() / b);
        x += 0.0137;
    }
    assert!(worst < 2e-7, "worst relative error {worst}");
    assert_eq!(exp(0.0), 1.0);
    assert!(exp(-1000.0) > 0.0 && exp(-1000.0) < 1.2e-38);
    assert!(exp(1000.0).is_finite());
    assert!(exp(f32::NAN).is_nan());
    assert!(sigmoid(f32::NAN).is_nan() && tanh(f32::NAN).is_nan());
}

#[test]
fn sigmoid_and_tanh_absolute_error() {
    let mut x = -30.0f32;
    while x < 30.0 {
        let s = 1.0 / (1.0 + (-(x as f64)).exp());
        assert!((sigmoid(x) as f64 - s).abs() < 2e-7, "sigmoid({x})");
        assert!((tanh(x) as f64 - (x as f64).tanh()).abs() < 3e-7, "tanh({x})");
        x += 0.0071;
    }
    assert_eq!(tanh(-50.0), -1.0);
    assert_eq!(tanh(50.0), 1.0);
}
