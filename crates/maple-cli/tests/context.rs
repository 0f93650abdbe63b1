//! `maple context` (Appendix F.5) and `maple eval --perturb reference`, through the real binary
//! on a tiny random Hopper dataset: the numbers file, the figures, both modes, and the errors for
//! runs that have no context.

mod common;
use common::{both, dataset, maple, ok, tmp, train_tiny};

fn train(data: &std::path::Path, run: &std::path::Path, algo: &str) {
    ok(&train_tiny(data, run, algo, &[]));
}

#[test]
fn context_writes_the_f5_numbers_and_figures_and_refuses_a_plain_sac_run() {
    let dir = tmp("context", "f5");
    let data = dataset(&dir);
    let run = dir.join("maple");
    train(&data, &run, "maple");
    let out = ok(&maple()
        .arg("context")
        .arg(&run)
        .args(["--states", "64", "--members", "3", "--steps", "40", "--disturb", "5,10"])
        .output()
        .unwrap());
    assert!(out.contains("model: 3 members × 64 states"), "{out}");
    assert!(out.contains("deployment nominal") && out.contains("deployment friction×0.5"), "{out}");
    let ctx = run.join("context");
    for f in
        ["context.json", "f5-model.png", "f5-model.svg", "f5-deployment.png", "f5-disturbance.svg"]
    {
        assert!(ctx.join(f).is_file(), "{f} missing");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ctx.join("context.json")).unwrap()).unwrap();
    let curves = j["model"]["curves"].as_array().unwrap();
    assert_eq!(curves.len(), 3);
    // Every member starts from the same 64 states.
    assert!(curves.iter().all(|c| c["rows"][0] == 64), "{curves:?}");
    assert_eq!(j["deployment"].as_array().unwrap().len(), 3, "nominal + Hopper's two frictions");
    assert_eq!(j["statistic"], "l1");
    // The default mode, under the run's own termination rule (the paper preset's), not the
    // official one.
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(config.contains("termination = \"paper\""), "{config}");
    assert_eq!((&j["mode"], &j["termination"]), (&"fresh".into(), &"paper".into()));
    assert_eq!(
        (&j["model"]["termination"], &j["model"]["sampling"]),
        (&"paper".into(), &"sample".into())
    );
    assert_eq!((&j["episodes"], &j["deployment"][0]["live"][0]), (&1.into(), &1.into()));
    assert!(
        out.contains("mode fresh: sampled acting") && out.contains("paper termination"),
        "{out}"
    );
    // The same command again gives the same numbers (every draw is seeded).
    let first = std::fs::read_to_string(ctx.join("context.json")).unwrap();
    ok(&maple()
        .arg("context")
        .arg(&run)
        .args(["--states", "64", "--members", "3", "--steps", "40", "--disturb", "5,10"])
        .output()
        .unwrap());
    assert_eq!(std::fs::read_to_string(ctx.join("context.json")).unwrap(), first);

    // The official `vis` reading: its settings reach the file, each curve a mean of episodes.
    let reference = run.join("context-reference");
    let out = ok(&maple()
        .arg("context")
        .arg(&run)
        .args(["--reference", "--states", "64", "--members", "3", "--steps", "40"])
        .args(["--disturb", "5,10", "--episodes", "3", "--out"])
        .arg(&reference)
        .output()
        .unwrap());
    assert!(out.contains("mode reference: deterministic acting, mean model steps"), "{out}");
    assert!(out.contains("deployment nominal: 3 episodes"), "{out}");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(reference.join("context.json")).unwrap())
            .unwrap();
    assert_eq!((&j["mode"], &j["model"]["termination"]), (&"reference".into(), &"paper".into()));
    assert_eq!(
        (&j["model"]["deterministic"], &j["model"]["sampling"]),
        (&true.into(), &"mean".into())
    );
    assert_eq!(j["disturb_kind"], serde_json::json!({ "constant": -4.0 }));
    assert_eq!(j["disturb_zero_last_action"], true);
    let nominal = &j["deployment"][0];
    assert_eq!((&nominal["episodes"], &nominal["live"][0]), (&3.into(), &3.into()));
    assert_eq!(nominal["returns"].as_array().unwrap().len(), 3);
    assert!(reference.join("f5-disturbance.png").is_file());
    let help = ok(&maple().args(["context", "--help"]).output().unwrap());
    assert!(help.contains("--reference") && help.contains("The default stays"), "{help}");
    let o =
        maple().arg("context").arg(&run).args(["--disturb-kind", "constant:x"]).output().unwrap();
    assert!(!o.status.success() && both(&o).contains("constant:V"), "{}", both(&o));

    let sac = dir.join("sac");
    train(&data, &sac, "sac-offline");
    let o = maple().arg("context").arg(&sac).output().unwrap();
    assert!(!o.status.success());
    assert!(both(&o).contains("only MAPLE's policy has a context"), "{}", both(&o));

    // The reference robustness set: one evaluation per perturbation, each in its own file.
    let out = ok(&maple()
        .arg("eval")
        .arg(&sac)
        .args(["--perturb", "reference", "--episodes", "1", "--max-steps", "20"])
        .output()
        .unwrap());
    assert!(out.contains("friction ×0.5") && out.contains("friction ×1.5"), "{out}");
    assert!(
        sac.join("eval-friction0.5.json").is_file() && sac.join("eval-friction1.5.json").is_file()
    );
}
