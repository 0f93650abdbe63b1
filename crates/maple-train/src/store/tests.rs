use super::*;
use maple_core::Rng;
use maple_dynamics::{EpochLog, Silent};

/// `n` transitions (S = 1, A = 1) of `s′ = 0.9·s + 0.5·a`.
fn transitions(n: usize, seed: u64) -> Transitions {
    let mut rng = Rng::new(seed);
    let s: Vec<f32> = (0..n).map(|_| rng.normal()).collect();
    let a: Vec<f32> = (0..n).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    let next: Vec<f32> = (0..n).map(|i| 0.9 * s[i] + 0.5 * a[i]).collect();
    Transitions {
        obs_dim: 1,
        act_dim: 1,
        observations: s.clone(),
        actions: a,
        next_observations: next,
        rewards: s,
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    }
}

fn config(seed: u64) -> DynamicsConfig {
    DynamicsConfig {
        members: 3,
        elites: 2,
        hidden_units: 8,
        hidden_layers: 2,
        hidden_decay: vec![2.5e-5, 5e-5],
        max_epochs: Some(2),
        seed,
        ..DynamicsConfig::default()
    }
}

/// Counts the fit's epochs.
#[derive(Default)]
struct Epochs(usize);

impl FitObserver for Epochs {
    fn on_epoch(&mut self, _log: &EpochLog) {
        self.0 += 1;
    }
}

impl StoreObserver for Epochs {}

/// Records the holders it is told to wait for.
#[derive(Default)]
struct Waits(Vec<String>);

impl FitObserver for Waits {}

impl StoreObserver for Waits {
    fn on_wait(&mut self, _entry: &Path, holder: &str) {
        self.0.push(holder.to_string());
    }
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("maple-store-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn store_fits_an_entry_once_and_links_it_into_every_run_that_needs_it() {
    let root = temp("share");
    let store = EnsembleStore::new(root.join("store"));
    let t = transitions(200, 1);
    let cfg = config(0);
    let mut first = Epochs::default();
    let a = root.join("run-a/dynamics");
    let entry = store.provide(&a, &t, "data.hdf5", &cfg, &mut first).unwrap();
    assert_eq!(first.0, 2, "the first run fits the entry");
    let entry = entry.unwrap();
    assert_eq!(entry, store.entry(&fingerprint(&t, "data.hdf5"), &cfg));
    // The second run with the same data and settings gets the same files without a fit.
    let mut second = Epochs::default();
    let b = root.join("run-b/dynamics");
    let again = store.provide(&b, &t, "data.hdf5", &cfg, &mut second).unwrap();
    assert_eq!((second.0, again.as_ref()), (0, Some(&entry)));
    for name in [ENSEMBLE_FILE, REPORT_FILE, CONFIG_FILE] {
        let want = std::fs::read(entry.join(name)).unwrap();
        assert_eq!(std::fs::read(a.join(name)).unwrap(), want, "{name}");
        assert_eq!(std::fs::read(b.join(name)).unwrap(), want, "{name}");
    }
    // The stored ensemble is the one the run would have fitted itself, to the bit.
    let own_dir = root.join("own/dynamics");
    fit_or_load(&own_dir, &t, "data.hdf5", &cfg, &mut Silent).unwrap();
    assert_eq!(
        std::fs::read(own_dir.join(ENSEMBLE_FILE)).unwrap(),
        std::fs::read(a.join(ENSEMBLE_FILE)).unwrap()
    );
    // The run's copy loads as a finished fit of its own (no refit), and survives the store.
    std::fs::remove_dir_all(&store.root).unwrap();
    let mut own = Epochs::default();
    let loaded = fit_or_load(&b, &t, "data.hdf5", &cfg, &mut own).unwrap();
    assert!(loaded.loaded && own.0 == 0);
    // A run that already holds an ensemble is left alone.
    assert!(!store.serves(&b) && store.serves(&root.join("run-c/dynamics")));
    assert_eq!(store.provide(&b, &t, "data.hdf5", &cfg, &mut Silent).unwrap(), None);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn store_entries_differ_by_data_and_by_fit_settings_only() {
    let store = EnsembleStore::new("/s");
    let (t, u) = (transitions(200, 1), transitions(200, 2));
    let e = |t: &Transitions, label: &str, cfg: &DynamicsConfig| {
        store.entry(&fingerprint(t, label), cfg)
    };
    let base = e(&t, "d", &config(0));
    assert_eq!(base, e(&t, "d", &config(0)));
    assert_ne!(base, e(&u, "d", &config(0)), "other data");
    assert_ne!(base, e(&t, "other-path", &config(0)), "the dataset path is part of the data");
    assert_ne!(base, e(&t, "d", &config(1)), "another model seed");
    let wider = DynamicsConfig { hidden_units: 16, ..config(0) };
    assert_ne!(base, e(&t, "d", &wider), "other widths");
}

#[test]
fn store_waits_for_the_process_that_holds_an_entry() {
    let root = temp("wait");
    let store = EnsembleStore::new(root.join("store"));
    let t = transitions(200, 1);
    let cfg = config(0);
    let entry = store.entry(&fingerprint(&t, "d"), &cfg);
    std::fs::create_dir_all(&entry).unwrap();
    // Another holder (a lock of this process taken on a second thread) releases it after a
    // moment; the provider waits, is told once who holds it, then fits.
    let lock = RunLock::acquire(&entry).unwrap();
    let release = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        drop(lock);
    });
    let mut waits = Waits::default();
    let run = root.join("run/dynamics");
    let got = store.provide(&run, &t, "d", &cfg, &mut waits);
    release.join().unwrap();
    assert_eq!(got.unwrap(), Some(entry));
    assert_eq!(waits.0.len(), 1, "{:?}", waits.0);
    assert!(run.join(ENSEMBLE_FILE).is_file());
    std::fs::remove_dir_all(&root).unwrap();
}
