use super::*;

const DEMO: &str = r#"
dir = "runs/sweeps/t"
[base]
algo = "maple"
env = "hopper"
dataset = "d.hdf5"
reduced = true
rollout_batch = 100
set = ["eval_max_steps=50"]
[axes]
"set.horizon" = [5, 10]
"set.lambda" = [1.0, 0.25]
seed = [0, 1]
[[exclude]]
"set.horizon" = 5
"set.lambda" = 0.25
"#;

fn parse(text: &str) -> Result<SweepFile, LabError> {
    SweepFile::parse(text, Path::new("sweeps/x.toml"))
}

#[test]
fn axes_expand_as_a_product_minus_exclusions() {
    let f = parse(DEMO).unwrap();
    assert_eq!(f.dir, PathBuf::from("runs/sweeps/t"));
    let pts = f.points();
    // 2 × 2 × 2 = 8, minus the 2 seeds of (H = 5, λ = 0.25).
    assert_eq!(pts.len(), 6);
    // Axes in the sorted order of their keys, the last varying fastest.
    let labels: Vec<String> = pts.iter().map(Point::label).collect();
    assert_eq!(labels[0], "seed=0 horizon=5 lambda=1.0");
    assert_eq!(labels[1], "seed=0 horizon=10 lambda=1.0");
    assert_eq!(labels[2], "seed=0 horizon=10 lambda=0.25");
    assert!(labels.iter().all(|l| !l.contains("horizon=5 lambda=0.25")));
    let s = pts[1].spec().unwrap();
    assert_eq!((s.algo, s.task, s.dataset.to_str()), (Algo::Maple, Task::Hopper, Some("d.hdf5")));
    assert_eq!((s.seed, s.reduced, s.flags.rollout_batch), (0, true, Some(100)));
    let o: Vec<String> = s.overrides.iter().map(|(k, v)| format!("{k}={v}")).collect();
    for want in ["horizon=10", "lambda=1.0", "eval_max_steps=50"] {
        assert!(o.contains(&want.to_string()), "{want} not in {o:?}");
    }
}

/// The labels of reports are the values as written: `1.0` is not shortened to `1`, `5e-2`
/// is not rewritten as `0.05`, strings lose their quotes; zipped keys too.
#[test]
fn values_keep_the_spelling_of_the_file() {
    let text = "[axes]\n\"set.lambda\" = [1.0, 5e-2]\nrollout_batch = [ 100 , 2_000 ]\n\
                [[zip]]\nenv = [\"hopper\", 'walker2d']\ndataset = [\"h.hdf5\", \"w.hdf5\"]\n";
    let f = parse(text).unwrap();
    let w = |k: &str| f.written[k].iter().map(String::as_str).collect::<Vec<_>>();
    assert_eq!(w("set.lambda"), ["1.0", "5e-2"]);
    assert_eq!(w("rollout-batch"), ["100", "2_000"]);
    assert_eq!(w("env"), ["hopper", "walker2d"]);
    assert_eq!(f.written.len(), 4);
}

#[test]
fn zipped_axes_vary_together_and_integers_match_floats() {
    let text = r#"
[base]
algo = "mopo"
[axes]
seed = [0, 1]
[[zip]]
env = ["hopper", "walker2d"]
dataset = ["h.hdf5", "w.hdf5"]
[[exclude]]
seed = 1.0
env = "walker2d"
"#;
    let f = parse(text).unwrap();
    assert_eq!(f.dir, PathBuf::from("runs/sweeps/x"));
    let labels: Vec<String> = f.points().iter().map(Point::label).collect();
    assert_eq!(
        labels,
        [
            "seed=0 dataset=h env=hopper",
            "seed=0 dataset=w env=walker2d",
            "seed=1 dataset=h env=hopper"
        ]
    );
}

#[test]
fn bad_sweep_files_are_refused_with_the_reason() {
    for (text, want) in [
        ("[base]\nout = \"x\"", "set by the sweep"),
        ("[axes]\nseed = 3", "must be a list"),
        ("[axes]\nseed = []", "empty list"),
        ("[[zip]]\nenv = [\"a\", \"b\"]\ndataset = [\"x\"]", "one length"),
        ("[axes]\nseed = [1]\n[[zip]]\nseed = [2]", "varied twice"),
        ("[axes]\n\"foo.bar\" = [1]", "only `set.<setting>`"),
        ("[[exclude]]", "empty"),
        ("sweep = 1", "unknown top-level key"),
        ("[axes", "not valid TOML"),
    ] {
        let e = format!("{:#}", parse(text).unwrap_err());
        assert!(e.contains(want), "{text:?}: {e}");
    }
    for (text, want) in [
        ("[base]\nenv = \"hopper\"\ndataset = \"d\"\nset = [3]", "KEY=VALUE"),
        ("[base]\nenv = \"hopper\"\ndataset = \"d\"\nthreads = 2", "unknown key `threads`"),
        ("[base]\nenv = \"hopper\"\ndataset = \"d\"\nepochs = \"two\"", "epochs must be"),
        ("[base]\nenv = \"hopper\"", "`dataset` is required"),
    ] {
        let e = parse(text).unwrap().points()[0].spec().unwrap_err().to_string();
        assert!(e.contains(want), "{text:?}: {e}");
    }
}

/// Every sweep file shipped in `sweeps/` parses and plans (every point a valid `maple
/// train` request), with the run count its header states.
#[test]
fn the_shipped_sweep_files_plan() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sweeps");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let f = SweepFile::read(&path).unwrap();
        let plan = crate::sweep::plan::plan(&f).unwrap_or_else(|e| panic!("{path:?}: {e:#}"));
        assert!(!plan.runs.is_empty(), "{path:?}");
        if path.ends_with("table2.toml") {
            assert_eq!(plan.runs.len(), 120);
        }
        if path.ends_with("f3.toml") {
            // F.3: Walker2d-medium at λ 0.25, Hopper-medium-expert at λ 1.0, nothing else.
            assert_eq!(plan.runs.len(), 72);
            for p in f.points() {
                let s = p.spec().unwrap();
                let lambda = s.overrides.iter().rev().find(|(k, _)| k == "lambda");
                let lambda = lambda.and_then(|(_, v)| v.as_float()).unwrap();
                let data = s.dataset.to_string_lossy().to_string();
                if data.contains("hopper-medium-expert") {
                    assert_eq!(lambda, 1.0, "{data}");
                } else {
                    assert!(data.contains("walker2d-medium.hdf5"), "{data}");
                    assert_eq!(lambda, 0.25, "{data}");
                }
            }
        }
        seen += 1;
    }
    assert!(seen >= 5, "{seen} sweep files in {dir:?}");
}

#[test]
fn no_axes_is_one_run() {
    let f = parse("[base]\nalgo = \"maple\"").unwrap();
    assert_eq!(f.points().len(), 1);
    assert_eq!(f.points()[0].label(), "");
}

/// The comparison suite sweeps like any algorithm: `algo` as an axis, its own table's keys as
/// `set.` axes, each point resolving to its algorithm's settings.
#[test]
fn the_comparison_suite_sweeps_by_algorithm_and_by_its_own_keys() {
    let text = r#"
[base]
env = "walker2d"
dataset = "walker2d-medium-replay.hdf5"
reduced = true
[axes]
algo = ["td3bc", "iql", "cql", "combo", "mobile"]
"#;
    let f = parse(text).unwrap();
    let algos: Vec<Algo> = f.points().iter().map(|p| p.spec().unwrap().algo).collect();
    assert_eq!(algos, [Algo::Td3Bc, Algo::Iql, Algo::Cql, Algo::Combo, Algo::Mobile]);
    for p in f.points() {
        let cfg = p.spec().unwrap().resolve().unwrap();
        let b = &cfg.baselines;
        let tables = [b.td3bc.is_some(), b.iql.is_some(), b.cql.is_some(), b.mobile.is_some()];
        assert_eq!(tables.iter().filter(|&&t| t).count(), 1, "{}", p.label());
    }
    let text = "[base]\nalgo = \"cql\"\nenv = \"hopper\"\ndataset = \"d.hdf5\"\n\
                [axes]\n\"set.cql.weight\" = [1.0, 5.0]\n";
    let f = parse(text).unwrap();
    let weights: Vec<f32> = f
        .points()
        .iter()
        .map(|p| p.spec().unwrap().resolve().unwrap().baselines.cql.unwrap().weight)
        .collect();
    assert_eq!(weights, [1.0, 5.0]);
}
