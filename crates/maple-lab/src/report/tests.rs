use super::*;
use crate::fixtures::{fake_eval, fake_run};

#[test]
fn report_tabulates_perturbed_evaluations() {
    let root = std::env::temp_dir().join(format!("maple-report-pert-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    for (d, algo, seed) in [("a", "maple", 0), ("b", "maple", 1), ("c", "mopo", 0)] {
        fake_run(&root.join(d), algo, seed, &["1", "2"]);
    }
    fake_eval(&root.join("a"), "eval.json", 40.0);
    fake_eval(&root.join("b"), "eval.json", 60.0);
    fake_eval(&root.join("a"), "eval-mass1.2.json", 30.0);
    fake_eval(&root.join("b"), "eval-mass1.2.json", 10.0);
    fake_eval(&root.join("c"), "eval-gravity0.5.json", 7.0);
    std::fs::write(root.join("c/eval-friction2.json"), "{ not json").unwrap();
    let mut dirs = Vec::new();
    discover(&root, &root.join("out"), &mut dirs).unwrap();
    let c = collect(&dirs);
    let t = robustness_table(&c).unwrap();
    assert!(t.starts_with("| task | dataset | algo | seeds | nominal | gravity0.5 | mass1.2 |"));
    assert!(t.contains("| hopper | hopper-medium | maple | 2 | 50.0 ± 10.0 | – | 20.0 ± 10.0 |"));
    assert!(t.contains("| hopper | hopper-medium | mopo | 1 | – | 7.0 ± 0.0 | – |"), "{t}");
    assert!(markdown(&c, &root.join("curves.png")).contains("## Perturbed dynamics"));
    // Without perturbed files there is no such table.
    std::fs::remove_file(root.join("c/eval-gravity0.5.json")).unwrap();
    std::fs::remove_file(root.join("a/eval-mass1.2.json")).unwrap();
    std::fs::remove_file(root.join("b/eval-mass1.2.json")).unwrap();
    assert!(robustness_table(&collect(&dirs)).is_none());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn report_groups_seeds_handles_lengths_and_missing_scores() {
    let root = std::env::temp_dir().join(format!("maple-report-unit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    // MAPLE: two seeds of different lengths; MOPO: one seed with a NaN epoch.
    fake_run(&root.join("a"), "maple", 0, &["10", "20", "30"]);
    fake_run(
        &root.join("b"),
        "maple",
        1,
        &["20", "40", "50", "60", "70", "80", "90", "100", "110", "120", "130"],
    );
    fake_run(&root.join("c"), "mopo", 0, &["5", "NaN", "15"]);
    fake_run(&root.join("noeval"), "mopo", 1, &["NaN", "NaN"]);
    std::fs::create_dir_all(root.join("nocol")).unwrap();
    std::fs::write(root.join("nocol/config.toml"), "algo = \"maple\"\ntask = \"hopper\"\n")
        .unwrap();
    std::fs::write(root.join("nocol/metrics.csv"), "epoch,updates\n0,1\n").unwrap();
    std::fs::create_dir_all(root.join("bad")).unwrap();
    std::fs::write(root.join("bad/config.toml"), "algo = [").unwrap();
    let mut dirs = Vec::new();
    discover(&root, &root.join("out"), &mut dirs).unwrap();
    assert_eq!(dirs.len(), 6, "{dirs:?}");
    let c = collect(&dirs);
    assert_eq!(c.groups.len(), 2);
    let key = |a: &str| ("hopper".to_string(), "/d/hopper-medium.hdf5".to_string(), a.into());
    let maple = &c.groups[&key("maple")];
    assert_eq!(maple.len(), 2);
    // Last epoch: 30 and 130; last tenth: 1 of 3 → 30, 2 of 11 → 125.
    assert_eq!((maple[0].last(), maple[1].last()), (30.0, 130.0));
    assert_eq!((maple[0].last_tenth(), maple[1].last_tenth()), (30.0, 125.0));
    let cv = curve(maple);
    assert_eq!(cv.len(), 11);
    assert_eq!(cv[0], (0.0, 15.0, 5.0, 2));
    assert_eq!(cv[10], (10.0, 130.0, 0.0, 1));
    let mopo = &c.groups[&key("mopo")];
    assert_eq!(mopo[0].scores, vec![(0.0, 5.0), (2.0, 15.0)]);
    let why: Vec<&str> = c.skipped.iter().map(|s| s.1.as_str()).collect();
    assert_eq!(why.len(), 3, "{why:?}");
    assert!(why.iter().any(|w| w.contains("no finite") && w.contains("--eval-episodes 0")));
    assert!(why.iter().any(|w| w.contains("no `eval/normalized_score` column")));
    assert!(why.iter().any(|w| w.contains("not valid TOML")));
    let t = table(&c);
    assert!(
        t.contains("| hopper | hopper-medium | maple | 2 | 3–11 | 80.0 ± 50.0 | 77.5 ± 47.5 | – |"),
        "{t}"
    );
    assert!(
        t.contains("| hopper | hopper-medium | mopo | 1 | 3 | 15.0 ± 0.0 | 15.0 ± 0.0 | – |"),
        "{t}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

/// Runs that differ in a setting are separate groups labelled by it; runs that differ only
/// in the seed or the checkpoint cadence are one group.
#[test]
fn runs_of_different_settings_are_never_averaged() {
    let root = std::env::temp_dir().join(format!("maple-report-set-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = |name: &str, seed: u64, extra: &str, score: &str| {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = format!(
            "algo = \"maple\"\ntask = \"hopper\"\ndataset = \"/d/hopper-medium.hdf5\"\n\
                 [maple]\nseed = {seed}\nlambda = 0.25\n{extra}\n[dynamics]\nmembers = 20\nseed = {seed}\n"
        );
        std::fs::write(dir.join("config.toml"), cfg).unwrap();
        let csv = format!("epoch,eval/normalized_score\n0,{score}\n");
        std::fs::write(dir.join("metrics.csv"), csv).unwrap();
        dir
    };
    let dirs = [
        run("a", 0, "horizon = 10\ncheckpoint_every = 10", "10"),
        run("b", 1, "horizon = 10\ncheckpoint_every = 5", "20"),
        run("c", 0, "horizon = 5\ncheckpoint_every = 10", "70"),
    ];
    let c = collect(&dirs);
    let labels: Vec<&str> = c.groups.keys().map(|k| k.2.as_str()).collect();
    assert_eq!(labels, ["maple [horizon=10]", "maple [horizon=5]"], "{:?}", c.groups.keys());
    let ten =
        &c.groups[&("hopper".into(), "/d/hopper-medium.hdf5".into(), "maple [horizon=10]".into())];
    assert_eq!(ten.len(), 2, "seeds 0 and 1 of horizon 10 (checkpoint cadence ignored)");
    assert_eq!(ten.iter().map(RunCurve::last).sum::<f64>(), 30.0);
    // Without the horizon-5 run, the two seeds form one plain `maple` group.
    let c = collect(&dirs[..2]);
    assert_eq!(c.groups.keys().map(|k| k.2.as_str()).collect::<Vec<_>>(), ["maple"]);
    std::fs::remove_dir_all(&root).ok();
}

/// A malformed anchor is an error that names the file and what it needs; a good one is read
/// by its column names, labelled by its stem.
#[test]
fn anchors_are_read_by_column_name() {
    let root = std::env::temp_dir().join(format!("maple-report-anchor-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(root.join("official.csv"), "epoch,seed8,mean\n0,5,6\n1,7,8\n").unwrap();
    let a = Anchor::read(&root.join("official.csv"), None).unwrap();
    assert_eq!((a.label.as_str(), a.points.clone()), ("official", vec![(0.0, 6.0), (1.0, 8.0)]));
    assert_eq!(Anchor::read(&root.join("official.csv"), Some("x")).unwrap().label, "x");
    for (text, want) in [
        ("x,y\n1,2\n", "`epoch` and `mean`"),
        ("epoch,mean\n1,two\n", "row 1: not a number"),
        ("epoch,mean\n", "no rows"),
    ] {
        std::fs::write(root.join("bad.csv"), text).unwrap();
        let e = Anchor::read(&root.join("bad.csv"), None).unwrap_err().to_string();
        assert!(e.contains("bad.csv") && e.contains(want), "{text:?}: {e}");
    }
    let e = Anchor::read(&root.join("missing.csv"), None).unwrap_err().to_string();
    assert!(e.contains("missing.csv") && e.contains("cannot read"), "{e}");
    std::fs::remove_dir_all(&root).ok();
}

/// A folder without runs, and a missing one, are refused with the reason.
#[test]
fn discovery_says_why_it_found_nothing() {
    let root = std::env::temp_dir().join(format!("maple-report-empty-{}", std::process::id()));
    std::fs::create_dir_all(root.join("a/b")).unwrap();
    let mut found = Vec::new();
    let e = discover(&root, &root.join("out"), &mut found).unwrap_err().to_string();
    assert!(e.contains("no run directory"), "{e}");
    let e = discover(&root.join("gone"), &root.join("out"), &mut found).unwrap_err().to_string();
    assert!(e.contains("no such directory"), "{e}");
    assert!(found.is_empty());
    std::fs::remove_dir_all(&root).ok();
}
