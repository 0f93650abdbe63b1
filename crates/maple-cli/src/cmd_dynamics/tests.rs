use super::*;
use maple_data::{Columns, Dataset, Provenance, write_d4rl};

#[test]
fn fit_writes_the_ensemble_and_a_second_run_loads_it() {
    let dir = std::env::temp_dir().join(format!("maple-cli-dynamics-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (n, s, act) = (400, 3, 2);
    let observations: Vec<f32> =
        (0..n * s).map(|i| ((i * 7919) % 101) as f32 / 50.0 - 1.0).collect();
    let cols = Columns {
        obs_dim: s,
        act_dim: act,
        actions: (0..n * act).map(|i| ((i * 104_729) % 13) as f32 / 6.0 - 1.0).collect(),
        rewards: observations.iter().step_by(s).copied().collect(),
        observations,
        terminals: (0..n).map(|i| i % 100 == 99).collect(),
        timeouts: vec![false; n],
        ..Columns::default()
    };
    let data = Dataset::from_columns(cols, Provenance::in_memory(None)).unwrap();
    let path = dir.join("toy-v0.hdf5");
    write_d4rl(&path, &data, &Default::default()).unwrap();
    let args = |max_epochs| DynamicsArgs {
        command: DynamicsCommand::Fit(FitArgs {
            dataset: path.clone(),
            models: 3,
            elites: None,
            out: dir.join("run"),
            max_epochs: Some(max_epochs),
            max_wall_secs: None,
            holdout: Some(50),
            seed: 1,
            drop_nonfinite: false,
            mopo_threshold: false,
            checkpoint_every: 1,
            quiet: true,
        }),
    };
    run(&args(1)).unwrap();
    let ens = dir.join("run/dynamics/ensemble.safetensors");
    assert!(ens.exists() && dir.join("run/dynamics/fit_report.json").exists());
    assert!(!dir.join("run/dynamics/fit_state").exists(), "the fit state is removed");
    let modified = std::fs::metadata(&ens).unwrap().modified().unwrap();
    run(&args(1)).unwrap(); // loads: the file is not rewritten
    assert_eq!(std::fs::metadata(&ens).unwrap().modified().unwrap(), modified);
    let (loaded, _) = maple_dynamics::Ensemble::load(&ens).unwrap();
    assert_eq!((loaded.members(), loaded.elites().len()), (3, 2));
    std::fs::remove_dir_all(&dir).unwrap();
}
