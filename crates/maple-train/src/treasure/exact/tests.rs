use super::*;

/// The paper's setup with ghost −1: optimal RRRRR / RRRRR / UUUUU = 5, 5, 50 → 20;
/// probe-reduce URRRR / URRRR / UUUUU = −1+4, 0+4, 50 → 57/3 = 19; always right 5.
#[test]
fn theoretical_returns_ghost_minus_one() {
    let r = References::compute(&TreasureConfig::default());
    assert_eq!(r.optimal.by_dynamics, [5.0, 5.0, 50.0]);
    assert_eq!(r.optimal.mean, 20.0);
    assert_eq!(r.probe_reduce.by_dynamics, [3.0, 4.0, 50.0]);
    assert_eq!(r.probe_reduce.mean, 19.0);
    assert_eq!(r.conservative.mean, 5.0);
    assert_eq!(r.always_up.mean, 15.0);
    assert_eq!(r.bayes_optimal, 19.0, "probe-reduce is Bayes-optimal");
    assert_eq!(r.probe_reduce.actions, ["URRRR", "URRRR", "UUUUU"].map(String::from));
    assert_eq!(r.optimal.actions, ["RRRRR", "RRRRR", "UUUUU"].map(String::from));
}

/// Ghost −10 (the optimal-policy paragraph): probe-reduce (−6 + 4 + 50)/3 = 16.
#[test]
fn theoretical_returns_ghost_minus_ten() {
    let cfg = TreasureConfig { ghost_reward: -10.0, ..Default::default() };
    let r = References::compute(&cfg);
    assert_eq!(r.optimal.mean, 20.0);
    assert_eq!(r.probe_reduce.by_dynamics, [-6.0, 4.0, 50.0]);
    assert_eq!(r.probe_reduce.mean, 16.0);
    assert_eq!(r.conservative.mean, 5.0);
    assert_eq!(r.bayes_optimal, 16.0);
}
