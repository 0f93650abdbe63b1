use super::*;
use maple_nn::AdamConfig;

#[test]
fn targets_clip_and_count() {
    let (r, d) = ([1.0, 0.0, 2.0], [0.0, 1.0, 0.0]);
    let (q1, q2, lp) = ([10.0, 5.0, -50.0], [12.0, 4.0, -60.0], [0.0, 0.0, 1.0]);
    let mut y = [0.0; 3];
    let c = bellman_targets(&r, &d, &q1, &q2, &lp, 0.5, 0.5, None, &mut y);
    assert_eq!(y, [6.0, 0.0, 2.0 + 0.5 * (-60.0 - 0.5)]);
    assert_eq!(c, TargetClips::default());
    let c = bellman_targets(&r, &d, &q1, &q2, &lp, 0.5, 0.5, Some((-10.0, 5.0)), &mut y);
    assert_eq!(y, [5.0, 0.0, -10.0]);
    assert_eq!(c, TargetClips { low: 1, high: 1 });
}

#[test]
fn actor_gradient_goes_to_the_smaller_critic_ties_to_the_first() {
    let (q1, q2) = ([1.0, 3.0, 2.0], [2.0, 1.0, 2.0]);
    let (mut d1, mut d2, mut dl) = ([9.0; 3], [9.0; 3], [9.0; 3]);
    let mut terms = Vec::new();
    actor_min_q_gradients(0.5, &[2.0; 3], &q1, &q2, 0.25, &mut d1, &mut d2, &mut dl, |t| {
        terms.push(t)
    });
    assert_eq!(terms, [0.0, 0.0, -1.0]);
    assert_eq!(d1, [-0.25, 0.0, -0.25]);
    assert_eq!(d2, [0.0, -0.25, 0.0]);
    assert_eq!(dl, [0.125; 3]);
}

#[test]
fn temperature_moves_towards_the_target_entropy() {
    // Entropy −mean log π = 1 above H̄ = −1: the loss gradient −(mean log π + H̄) = 2 > 0,
    // so log α falls.
    let mut la = 0.0f32;
    let mut opt = Adam::new(AdamConfig::torch_adam(0.1), 1);
    let l = temperature_step(&mut la, &mut opt, -1.0f64, -1.0, true);
    assert_eq!(l, 0.0);
    assert!(la < 0.0);
    let before = la;
    temperature_step(&mut la, &mut opt, -1.0f32, -1.0, false);
    assert_eq!(la, before);
}

#[test]
fn update_orders_deserialize_by_name() {
    let o: UpdateOrder = serde_json::from_str("\"critic_alpha_actor\"").unwrap();
    assert_eq!(o, UpdateOrder::CriticAlphaActor);
    assert_eq!(
        serde_json::to_string(&UpdateOrder::CriticActorAlpha).unwrap(),
        "\"critic_actor_alpha\""
    );
}
