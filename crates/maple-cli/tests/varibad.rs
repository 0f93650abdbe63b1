//! Table 2's VariBAD pair through the real binary on a tiny random Hopper dataset: `maple train
//! --algo varibad-maple | varibad` records the auxiliary task and (for `varibad`) MAPLE's
//! constraints dropped, reports the `train/vae_*` columns, and the runs go through the same
//! `maple eval`, `context`, `export` and `report` as MAPLE's; bad VAE settings are refused.

mod common;
use common::{both, dataset, maple, ok, tmp, train_tiny};

fn train(data: &std::path::Path, run: &std::path::Path, algo: &str, extra: &[&str]) -> String {
    both(&train_tiny(data, run, algo, extra))
}

/// The value of `column` in every row of `metrics.csv`.
fn column(run: &std::path::Path, column: &str) -> Vec<f64> {
    let csv = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let k = lines.next().unwrap().split(',').position(|c| c == column).unwrap();
    lines.map(|l| l.split(',').nth(k).unwrap().parse().unwrap()).collect()
}

#[test]
fn the_varibad_pair_train_evaluate_export_and_report_like_maple() {
    let dir = tmp("varibad", "pair");
    let data = dataset(&dir);
    for algo in ["varibad-maple", "varibad"] {
        let run = dir.join(algo);
        // VariBAD's rollouts are whole 1000-step episodes: 5 of them (20 windows of 50 each).
        let few: &[&str] = if algo == "varibad" { &["--set", "rollout_batch=5"] } else { &[] };
        let out = train(&data, &run, algo, &[&["--set", "vae.decoder_hidden=[16]"], few].concat());
        assert!(run.join("checkpoints/agent.safetensors").is_file(), "{out}");
        let cfg = std::fs::read_to_string(run.join("config.toml")).unwrap();
        assert!(cfg.contains(&format!("algo = \"{algo}\"")), "{cfg}");
        assert!(cfg.contains("[settings.vae]") && cfg.contains("decoder_hidden = [16]"), "{cfg}");
        assert!(cfg.contains("kl_weight = 0.1"), "{cfg}");
        if algo == "varibad" {
            assert!(cfg.contains("horizon = 1000") && cfg.contains("bptt_window = 50"), "{cfg}");
            assert!(cfg.contains("lambda = 0.0"), "{cfg}");
        }
        for c in ["train/vae_state", "train/vae_reward", "train/vae_kl"] {
            let v = column(&run, c);
            assert!(v.len() == 2 && v.iter().all(|x| x.is_finite() && *x >= 0.0), "{c}: {v:?}");
        }
        let out = ok(&maple().arg("eval").arg(&run).args(["--episodes", "1"]).output().unwrap());
        assert!(run.join("eval.json").is_file(), "{out}");
        ok(&maple()
            .arg("context")
            .arg(&run)
            .args(["--states", "32", "--members", "3", "--steps", "30", "--disturb", "5"])
            .output()
            .unwrap());
        assert!(run.join("context/context.json").is_file());
        let out = ok(&maple()
            .arg("export")
            .arg(&run)
            .arg("--onnx")
            .arg(dir.join(format!("{algo}.onnx")))
            .output()
            .unwrap());
        // VariBAD's encoder also reads the previous reward.
        let inputs = if algo == "varibad" {
            "inputs: observation,prev_action,hidden,prev_reward\n"
        } else {
            "inputs: observation,prev_action,hidden\n"
        };
        assert!(out.contains(inputs), "{out}");
    }
    // MAPLE beside them: no auxiliary columns.
    let run = dir.join("maple");
    train(&data, &run, "maple", &[]);
    assert!(column(&run, "train/vae_kl").iter().all(|x| x.is_nan()));
    let report = dir.join("report");
    ok(&maple().arg("report").arg(&dir).arg("--out").arg(&report).output().unwrap());
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    for algo in ["varibad-maple", "varibad", "maple"] {
        assert!(md.contains(&format!("| {algo} ")), "{algo} missing from\n{md}");
    }
    // The diagnostics show the auxiliary task's last-epoch terms for the pair only.
    let diag = |algo: &str| {
        let row = md.lines().rfind(|l| l.contains(&format!("| {algo} |"))).unwrap();
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        (cells[cells.len() - 4].to_string(), cells[cells.len() - 3].to_string())
    };
    assert!(md.contains("VAE Δs error | VAE KL"), "{md}");
    for algo in ["varibad-maple", "varibad"] {
        let (st, kl) = diag(algo);
        assert!(st.parse::<f64>().is_ok() && kl.parse::<f64>().is_ok(), "{algo}: {st} {kl}");
    }
    assert_eq!(diag("maple"), ("–".to_string(), "–".to_string()));
    // Bad settings: a negative weight, and a VAE setting for an algorithm without one.
    let bad = train(&data, &dir.join("bad"), "varibad-maple", &["--set", "vae.kl_weight=-1"]);
    assert!(bad.contains("vae.kl_weight"), "{bad}");
    let bad = train(&data, &dir.join("bad2"), "maple", &["--set", "vae.kl_weight=1"]);
    assert!(bad.contains("unknown setting \"vae.kl_weight\""), "{bad}");
    // 50 whole-episode rollouts are 1,000 windows: more than a 500-window pool holds.
    let bad = train(&data, &dir.join("bad3"), "varibad", &[]);
    assert!(bad.contains("rollout_batch") && bad.contains("model_pool_rows"), "{bad}");
    std::fs::remove_dir_all(&dir).ok();
}
