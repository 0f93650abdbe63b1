use super::*;

/// The paper's sizes with `members` predicted per rollout step.
fn paper_dims(members: usize) -> Dims {
    Dims {
        obs: 11,
        act: 3,
        rnn: 128,
        embed: 16,
        mlp: 256,
        ens_hidden: 200,
        ens_layers: 4,
        members_predicted: members,
        batch: 256,
        horizon: 10,
    }
}

#[test]
fn the_update_parts_sum_to_the_update() {
    let d = paper_dims(14);
    let sum: f64 = d.update_parts(2278.0).iter().map(|p| p.1).sum();
    assert!((sum / d.update_flops(2278.0) - 1.0).abs() < 1e-12);
}

/// The model's counts at the paper's sizes against the hand counts of
/// docs/PERFORMANCE.md ("The MAPLE epoch in FLOPs"): ensemble member 127,600 MACs, policy GRU
/// step 54,528, actor 73,984.
#[test]
fn flop_model_matches_the_hand_counts() {
    let d = paper_dims(20);
    assert_eq!(d.member(), 127_600.0);
    assert_eq!(d.gru_step(), 54_528.0);
    assert_eq!(d.actor(), 73_984.0);
    // 20 members + policy: 2.68 M MACs per row-step.
    let per_row = d.rollout_step_flops() / 2.0;
    assert!((per_row - 2_682_560.0).abs() < 1.0, "{per_row}");
    // The windowed GRU work: 279 M forward + 28 M extra steps + 531 M backward.
    let windowed = d.update_flops(0.0) / 2.0;
    assert!((windowed - 837.94e6).abs() < 0.1e6, "{windowed}");
}

#[test]
fn the_fma_loop_measures_a_positive_rate() {
    if let Some(g) = fma_peak_gflops(1, 0.02) {
        assert!(g > 1.0 && g < 1e4, "{g}");
    }
}
