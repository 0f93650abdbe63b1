use super::*;
use maple_dynamics::StopReason;
use maple_lab::fixtures::{fake_run, fit_report_json};
use maple_lab::report::{diagnostics_table, markdown, suite_terms_table, table};

/// The whole command: files written, the out folder not mistaken for a run, runs without
/// scores listed as left out; nothing to report is an error that says why.
#[test]
fn report_writes_its_files_and_refuses_nothing_to_report() {
    let root = std::env::temp_dir().join(format!("maple-report-cmd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    fake_run(&root.join("a"), "maple", 0, &["10", "20", "30"]);
    fake_run(&root.join("b"), "maple", 1, &["20", "40"]);
    fake_run(&root.join("noeval"), "mopo", 1, &["NaN", "NaN"]);
    let out = root.join("out");
    run(&ReportArgs::new(vec![root.clone()], out.clone())).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Left out") && md.contains("noeval"), "{md}");
    assert!(std::fs::read_to_string(out.join("curves.svg")).unwrap().contains("maple (2 seeds)"));
    assert_eq!(&std::fs::read(out.join("curves.png")).unwrap()[1..4], b"PNG");
    // Nothing to report is an error that says why.
    let e = run(&ReportArgs::new(vec![root.join("noeval")], out.clone())).unwrap_err().to_string();
    assert!(e.contains("no evaluation scores"), "{e}");
    let e = run(&ReportArgs::new(vec![root.join("missing")], out)).unwrap_err();
    assert!(e.to_string().contains("no such directory"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

/// The behaviour data's score (from the dataset file, as `maple inspect` computes it), the
/// paper's Table 2 cell, and the diagnostics table from the last metrics row and the
/// ensemble's fit report.
#[test]
fn report_shows_the_data_level_the_paper_and_diagnostics() {
    let root = std::env::temp_dir().join(format!("maple-report-extra-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let data = root.join("hopper-medium.hdf5");
    crate::cmd_eval::tests::tiny_dataset(&data);
    let want = maple_data::inspect(&data).unwrap().normalized_score.unwrap().score.mean;
    let run = |dir: &Path, task: &str, dataset: &Path, algo: &str| {
        std::fs::create_dir_all(dir).unwrap();
        let cfg = format!(
            "algo = \"{algo}\"\ntask = \"{task}\"\ndataset = \"{}\"\n[maple]\nseed = 0\n",
            dataset.display()
        );
        std::fs::write(dir.join("config.toml"), cfg).unwrap();
        std::fs::write(
            dir.join("metrics.csv"),
            "epoch,rollout/mean_length,train/alpha,train/target_clipped_low,\
                 eval/normalized_score\n0,9.0,0.5,0.25,10\n1,8.0,0.25,NaN,20\n",
        )
        .unwrap();
    };
    run(&root.join("h"), "hopper", &data, "maple");
    run(&root.join("w"), "walker2d", &root.join("walker2d-medium-replay.hdf5"), "maple");
    std::fs::create_dir_all(root.join("w/dynamics")).unwrap();
    let json = fit_report_json(vec![0, 2], vec![1.0, 100.0, 3.0], 5, StopReason::MaxEpochs, 1.0);
    std::fs::write(root.join("w/dynamics/fit_report.json"), json).unwrap();
    let c = collect(&[root.join("h"), root.join("w")]);
    let t = table(&c);
    let hopper_row = t.lines().find(|l| l.contains("| hopper |")).unwrap();
    assert!(hopper_row.ends_with(&format!("| {want:.1} | – |")), "{hopper_row}");
    let walker_row = t.lines().find(|l| l.contains("| walker2d |")).unwrap();
    assert!(walker_row.ends_with("| – | 76.7 ± 3.8 |"), "{walker_row}");
    let d = diagnostics_table(&c);
    let w = d.lines().find(|l| l.contains("| walker2d |")).unwrap();
    // Last row: length 8, α 0.25, clipped-low NaN → "–", no VAE columns (MAPLE) → "–";
    // holdout over elites (1 + 3) / 2.
    assert!(w.contains("| 8.000 | – |") && w.contains("| – | 0.250 | – | – | 2.000 |"), "{w}");
    let md = markdown(&c, &root.join("curves.png"));
    assert!(md.contains("## Diagnostics (last epoch)"), "{md}");
    let f = figure(&c, None);
    let lines: usize = f
        .panels
        .iter()
        .map(|p| match p {
            Panel::Line(l) => l.ref_lines.len(),
            _ => 0,
        })
        .sum();
    assert_eq!(lines, 1, "one dashed data line: hopper's file exists, walker2d's does not");
    std::fs::remove_dir_all(&root).ok();
}

/// The comparison suite's terms: a line per group that has any (CQL with its gap and α′, IQL
/// with its three), none for MAPLE's, and no table at all for a report of MAPLE alone.
#[test]
fn suite_terms_are_tabled_for_the_groups_that_have_them() {
    let root = std::env::temp_dir().join(format!("maple-report-suite-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = |name: &str, algo: &str, header: &str, rows: &[&str]| {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = format!(
            "algo = \"{algo}\"\ntask = \"hopper\"\ndataset = \"/d/hopper-medium.hdf5\"\n[settings]\nseed = 0\n"
        );
        std::fs::write(dir.join("config.toml"), cfg).unwrap();
        let csv = format!("epoch,{header},eval/normalized_score\n{}\n", rows.join("\n"));
        std::fs::write(dir.join("metrics.csv"), csv).unwrap();
    };
    run("maple", "maple", "train/cql_gap", &["0,NaN,10", "1,NaN,20"]);
    let c = collect(&[root.join("maple")]);
    assert!(suite_terms_table(&c).is_none());
    assert!(!markdown(&c, Path::new("c.png")).contains("CQL gap"));
    run("cql", "cql", "train/cql_gap,train/cql_alpha_prime", &["0,9,1,5", "1,4.5,2,6"]);
    run("iql", "iql", "train/value_loss,train/v_mean,train/adv_weight_mean", &["0,0.5,30,1.5,7"]);
    let c = collect(&[root.join("maple"), root.join("cql"), root.join("iql")]);
    let t = suite_terms_table(&c).unwrap();
    let line =
        |algo: &str| t.lines().find(|l| l.contains(&format!("| {algo} |"))).map(str::to_string);
    assert!(line("maple").is_none(), "{t}");
    assert!(line("cql").unwrap().ends_with("| 4.500 | 2.000 | – | – | – | – | – | – |"), "{t}");
    assert!(
        line("iql").unwrap().ends_with("| – | – | – | – | 0.500 | 30.000 | 1.500 | – |"),
        "{t}"
    );
    assert!(markdown(&c, Path::new("c.png")).contains("| task | dataset | algo | CQL gap | α′ |"));
    std::fs::remove_dir_all(&root).ok();
}

/// A model-free run's zero rollout columns and a temperature-free algorithm's α = 0 are shown
/// as not measured (`–`), a model-based run's as measured.
#[test]
fn diagnostics_leave_out_what_an_algorithm_does_not_measure() {
    let root = std::env::temp_dir().join(format!("maple-report-diag-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = |algo: &str, row: &str| {
        let dir = root.join(algo);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = format!(
            "algo = \"{algo}\"\ntask = \"hopper\"\ndataset = \"/d/hopper-medium.hdf5\"\n[settings]\nseed = 0\n"
        );
        std::fs::write(dir.join("config.toml"), cfg).unwrap();
        let csv = format!(
            "epoch,rollout/rows,rollout/mean_length,train/alpha,eval/normalized_score\n{row}\n"
        );
        std::fs::write(dir.join("metrics.csv"), csv).unwrap();
    };
    run("td3bc", "0,0,0,0,10");
    run("mopo", "0,50,4.5,0.25,10");
    let d = diagnostics_table(&collect(&[root.join("td3bc"), root.join("mopo")]));
    let line = |algo: &str| d.lines().find(|l| l.contains(&format!("| {algo} |"))).unwrap();
    assert!(line("td3bc").contains("| td3bc | – | – | – | – | – | – | – |"), "{d}");
    assert!(line("mopo").contains("| mopo | 4.500 |") && line("mopo").contains("| 0.250 |"), "{d}");
    std::fs::remove_dir_all(&root).ok();
}

/// The committed-files path of the campaign: run folders holding only their small files
/// (the dataset file absent, its score in the folder's `dataset.json`), ensembles beside
/// them, an anchor curve, and the report written into a results document's section —
/// twice, the second time replacing the first.
#[test]
fn committed_small_files_regenerate_a_results_section() {
    let root = std::env::temp_dir().join(format!("maple-report-camp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let ds = root.join("campaign/walker2d-medium-replay");
    let fake = |name: &str, algo: &str, seed: u64, scores: &[f64]| {
        let dir = ds.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = format!(
            "algo = \"{algo}\"\ntask = \"walker2d\"\n\
                 dataset = \"/gone/walker2d-medium-replay.hdf5\"\n[settings]\nseed = {seed}\n"
        );
        std::fs::write(dir.join("config.toml"), cfg).unwrap();
        let mut csv = String::from("epoch,updates,rollout/penalty_mean,eval/normalized_score\n");
        for (e, s) in scores.iter().enumerate() {
            csv.push_str(&format!("{e},{},0.5,{s}\n", 1000 * (e + 1)));
        }
        std::fs::write(dir.join("metrics.csv"), csv).unwrap();
    };
    fake("maple-s0", "maple", 0, &[5.0, 20.0, 30.0]);
    fake("maple-s1", "maple", 1, &[5.0, 10.0, 20.0]);
    fake("mopo-s0", "mopo", 0, &[1.0, 2.0, 3.0, 4.0]);
    std::fs::write(
        ds.join("dataset.json"),
        r#"{"normalized_score": {"score": {"mean": 7.07, "std": 7.2}}}"#,
    )
    .unwrap();
    std::fs::create_dir_all(ds.join("ensembles/m20")).unwrap();
    std::fs::write(
        ds.join("ensembles/m20/fit_state.json"),
        r#"{"epoch": 120, "wall_secs": 7200.0, "best_epoch": [119, 100]}"#,
    )
    .unwrap();
    std::fs::create_dir_all(ds.join("ensembles/m7")).unwrap();
    std::fs::write(
        ds.join("ensembles/m7/fit_report.json"),
        fit_report_json(vec![0, 1], vec![0.25, 0.75, 9.0], 90, StopReason::EarlyStopped, 3600.0),
    )
    .unwrap();
    let anchor = root.join("official.csv");
    std::fs::write(&anchor, "epoch,seed8,mean\n0,5,6\n1,7,8\n2,9,10\n50,60,61\n").unwrap();
    let results = root.join("docs/RESULTS.md");
    std::fs::create_dir_all(results.parent().unwrap()).unwrap();
    std::fs::write(&results, "# Results\n\n## Campaign\n").unwrap();
    let out = root.join("docs/img/campaign-walker2d-medium-replay");
    let args = ReportArgs {
        runs: vec![ds.clone()],
        out: out.clone(),
        anchor: Some(anchor),
        anchor_label: Some("official MAPLE-200 (walker2d-medium-expert)".into()),
        section: Some(results.clone()),
    };
    run(&args).unwrap();
    let first = std::fs::read_to_string(&results).unwrap();
    assert!(first.starts_with("# Results\n\n## Campaign\n"), "{first}");
    assert!(first.contains("<!-- BEGIN maple report campaign-walker2d-medium-replay -->"));
    // The data's score from dataset.json; MAPLE's last-10 % means 30 and 20 → 25 ± 5.
    let row = first.lines().find(|l| l.contains("| maple |")).unwrap();
    assert!(
        row.contains("| 2 | 3 | 25.0 ± 5.0 | 25.0 ± 5.0 |") && row.contains("| 7.1 |"),
        "{row}"
    );
    assert!(first.contains("(behaviour data 7.1)"), "{first}");
    let maple_line = first.lines().find(|l| l.contains("  - **maple**")).unwrap();
    assert!(maple_line.contains("above the data, above mopo (at 4 epochs)"), "{maple_line}");
    let mopo_line = first.lines().find(|l| l.contains("  - **mopo**")).unwrap();
    assert!(
        mopo_line.contains("below the data") && mopo_line.contains("after 4000 updates"),
        "{mopo_line}"
    );
    assert!(first.contains("not reported yet: MOPO-loose, offline SAC."), "{first}");
    assert!(
        first.contains(
            "| `ensembles/m20` | fitting (unfinished; 1 of 2 members improved in its last \
                 epoch) | 120 | 2.00 | – |"
        ),
        "{first}"
    );
    assert!(first.contains("\n#### Reading\n"), "headings sit under the document's ###");
    assert!(
        first.contains("| `ensembles/m7` | fitted (early_stopped) | 90 | 1.00 | 0.500 |"),
        "{first}"
    );
    assert!(first.contains("![learning curves](img/campaign-walker2d-medium-replay/curves.png)"));
    // The anchor is drawn up to the runs' last epoch (3 points of 4), dashed, labelled.
    let svg = std::fs::read_to_string(out.join("curves.svg")).unwrap();
    assert!(
        svg.contains("official MAPLE-200 (walker2d-medium-expert)"),
        "anchor not in the figure"
    );
    let c = collect(&[ds.join("maple-s0")]);
    let a = Anchor::read(&root.join("official.csv"), None).unwrap();
    assert_eq!(a.label, "official");
    let Panel::Line(p) = &figure(&c, Some(&a)).panels[0] else { panic!("a line panel") };
    assert_eq!(p.series.last().unwrap().points, vec![(0.0, 6.0), (1.0, 8.0), (2.0, 10.0)]);
    // Again with a longer run: the section is replaced, not repeated.
    fake("maple-s1", "maple", 1, &[5.0, 10.0, 20.0, 40.0]);
    run(&args).unwrap();
    let second = std::fs::read_to_string(&results).unwrap();
    assert_eq!(second.matches("BEGIN maple report").count(), 1, "{second}");
    assert!(second.contains("| 2 | 3–4 |"), "{second}");
    // A malformed anchor is an error that names the file.
    std::fs::write(root.join("bad.csv"), "x,y\n1,2\n").unwrap();
    let e = Anchor::read(&root.join("bad.csv"), None).unwrap_err().to_string();
    assert!(e.contains("bad.csv") && e.contains("`epoch` and `mean`"), "{e}");
    std::fs::remove_dir_all(&root).ok();
}
