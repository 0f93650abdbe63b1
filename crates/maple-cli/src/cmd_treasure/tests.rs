use super::*;

/// A tiny run writes every promised file.
#[test]
fn smoke_run_writes_every_output() {
    let out = std::env::temp_dir().join(format!("maple-treasure-smoke-{}", std::process::id()));
    let args = TreasureArgs {
        seeds: 2,
        ghost: -10.0,
        out: out.clone(),
        iterations: Some(2),
        base_seed: 0,
        treasure_percent: Some(60),
    };
    run(&args).unwrap();
    for f in [
        "fig3_learning_curves.png",
        "fig3_learning_curves.svg",
        "fig4_cumulative_reward.png",
        "fig4_cumulative_reward.svg",
        "fig5_trajectories.png",
        "fig5_trajectories.svg",
        "fig_theorem1.png",
        "report.md",
        "results.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(json["results"]["config"]["env"]["ghost_reward"], -10.0);
    assert_eq!(json["results"]["references"]["probe_reduce"]["mean"], 16.0);
    std::fs::remove_dir_all(&out).ok();
}
