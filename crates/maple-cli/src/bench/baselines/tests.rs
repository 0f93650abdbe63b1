use super::*;

/// Two steps of a workload built from `seed`, as bits.
fn two_steps(w: &mut dyn Workload) -> [u32; 2] {
    [w.step().to_bits(), w.step().to_bits()]
}

/// A workload's name and its constructor from a seed.
type Named = (&'static str, fn(u64) -> Box<dyn Workload>);

#[test]
fn every_baseline_workload_is_finite_and_reproducible() {
    let build: [Named; 5] = [
        ("td3bc_update", |s| Box::new(Td3BcUpdate::new(s))),
        ("iql_update", |s| Box::new(IqlUpdate::new(s))),
        ("cql_update", |s| Box::new(ConservativeUpdate::cql(s))),
        ("combo_update", |s| Box::new(ConservativeUpdate::combo(s))),
        ("mobile_update", |s| Box::new(MobileUpdate::new(s))),
    ];
    for (name, make) in build {
        let (mut a, mut b) = (make(3), make(3));
        assert_eq!(a.name(), name);
        let (x, y) = (two_steps(a.as_mut()), two_steps(b.as_mut()));
        assert!(x.iter().all(|&v| f32::from_bits(v).is_finite()), "{name}: {x:?}");
        assert_eq!(x, y, "{name}: the same seed must give the same bits");
    }
}

#[test]
fn td3bc_step_is_one_policy_freq_cycle() {
    let mut w = Td3BcUpdate::new(0);
    w.step();
    // policy_freq 2: one workload step = updates 1 (critics) and 2 (critics + actor).
    assert_eq!(w.agent.updates(), 2);
}

#[test]
fn conservative_workloads_split_the_batch_as_cql_and_combo_do() {
    let cql = ConservativeUpdate::cql(0);
    let combo = ConservativeUpdate::combo(0);
    assert_eq!((cql.n_real, combo.n_real), (256, 128));
    let (c, k) = (cql.agent.config(), combo.agent.config());
    assert_eq!(
        c.conservative.as_ref().map(|x| (x.samples, x.states)),
        Some((10, ConservativeStates::All))
    );
    assert_eq!(
        k.conservative.as_ref().map(|x| (x.samples, x.states)),
        Some((10, ConservativeStates::Model))
    );
    assert_eq!((c.hidden.len(), k.hidden.len()), (2, 3));
    assert!(!c.backup_entropy && !k.backup_entropy);
}

#[test]
fn mobile_penalises_model_rows_once_per_step() {
    let mut w = MobileUpdate::new(0);
    // 256 × 0.05 = 12.8, truncated: 12 real rows, 244 model rows.
    assert_eq!(w.n_real, 12);
    let drop = |w: &MobileUpdate| -> f64 {
        let m = ROWS - w.n_real;
        (w.n_real..ROWS).map(|i| (w.rew[i] - w.batch.rew[i]) as f64).sum::<f64>() / m as f64
    };
    w.step();
    let first = drop(&w);
    assert_eq!(w.batch.rew[..12], w.rew[..12], "real rows keep their reward");
    assert!(first > 0.0, "β·u > 0 on the model rows ({first})");
    w.step();
    w.step();
    // Restored every step: the third step's drop is its own β·u, not the sum of three (≈ 3×).
    let third = drop(&w);
    assert!((0.5..1.5).contains(&(third / first)), "first {first}, third {third}");
}
