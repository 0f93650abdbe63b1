use super::*;
use crate::treasure::exact::{conservative_actions, probe_reduce_actions};

/// For the ideal probe-reduce vs always-right policies with ghost −1:
/// ghost: J_a = 3, J_c = 5, Δ_c = 0, N_m = 0, Δ_p = 1 − (−1) = 2: 3 − 5 ≥ 0 − 2 − 0 (tight);
/// nothing: Δ_p = 1 − 0 = 1: 4 − 5 ≥ −1; treasure: N_m = −1, Δ_p = 0, Δ_c = 45: 45 ≥ 45.
#[test]
fn probe_reduce_vs_conservative_terms() {
    let cfg = TreasureConfig::default();
    let c = Trajectory::of(&cfg, Dynamics::Ghost, &conservative_actions(&cfg));
    let want = [(0, 2.0, 0.0, -2.0), (0, 1.0, 0.0, -1.0), (-1, 0.0, 45.0, 45.0)];
    for (d, (n_m, dp, dc, lhs)) in Dynamics::ALL.into_iter().zip(want) {
        let a = Trajectory::of(&cfg, d, &probe_reduce_actions(&cfg, d));
        let c = Trajectory::of(&cfg, d, &c.moves());
        let t = theorem1(&cfg, d, &a, &c, 1.0);
        assert_eq!((t.n_m, t.delta_p, t.delta_c, t.lhs), (n_m, dp, dc, lhs), "{d:?}");
        assert_eq!(t.j_rho_delta, 0.0);
        assert!(t.holds && t.slack.abs() < 1e-12);
    }
}

/// A policy that probes twice and then acts optimally: N_m = 1.
#[test]
fn late_reduction_counts_in_n_m() {
    let cfg = TreasureConfig::default();
    let d = Dynamics::Nothing;
    let a = Trajectory::of(&cfg, d, &[Move::Up, Move::Up, Move::Right, Move::Right, Move::Right]);
    let c = Trajectory::of(&cfg, d, &conservative_actions(&cfg));
    let t = theorem1(&cfg, d, &a, &c, 1.0);
    assert_eq!((t.n_m, t.delta_p, t.lhs, t.rhs), (1, 2.0, -2.0, -2.0));
    assert!(t.holds);
}
