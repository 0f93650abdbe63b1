use super::*;

#[test]
fn guard_names_the_metric_and_the_q_bound() {
    let ok = UpdateMeans { q1_mean: 10.0, target_q_mean: None, ..UpdateMeans::default() };
    assert!(check_updates(0, &ok, 1e6).is_ok());
    let e = check_updates(3, &UpdateMeans { actor_loss: f64::NAN, ..ok }, 1e6).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("epoch 3") && msg.contains("train/actor_loss"), "{msg}");
    let e = check_updates(1, &UpdateMeans { q1_mean: -2e6, ..ok }, 1e6).unwrap_err();
    assert!(e.to_string().contains("train/q1_mean") && e.to_string().contains("|Q|"), "{e}");
    let e = check_updates(1, &UpdateMeans { target_q_mean: Some(f64::INFINITY), ..ok }, 1e6);
    assert!(e.unwrap_err().to_string().contains("train/target_q_mean"));
    let e = check_updates(2, &UpdateMeans { vae: Some([0.1, f64::NAN, 0.3]), ..ok }, 1e6);
    assert!(e.unwrap_err().to_string().contains("train/vae_reward"));
    let mut ck = Checkpoint::new();
    ck.insert("a", &[2], &[1.0, 2.0]);
    assert_eq!(non_finite_tensor(&ck), None);
    ck.insert("b", &[1], &[f32::NAN]);
    assert_eq!(non_finite_tensor(&ck), Some("b"));
}
