//! Golden bit patterns of both SAC agents' updates: three updates of [`Sac`] and of
//! [`ContextSac`] (plain, with the Q-target clip, with the frozen policy extractor) on fixed
//! batches and seeds, hashed bit by bit (FNV-1a over every parameter tensor of the checkpoint —
//! actor, critics, targets, `log α` — and every metric of every update).
//!
//! The constants were captured from the unchanged code at commit 3adaa2a on the development
//! machine (x86-64-v3, `.cargo/config.toml`'s flags), before the shared SAC core
//! (`maple_agents::sac_core`) and the update-order setting existed: with the default
//! configuration every number of an update must stay bitwise what it was. A change of
//! `gemm`'s kernels or of the target CPU features may change the bits legitimately; then
//! re-capture them from a commit known to be right (print with `--nocapture`). Because `gemm`
//! picks its kernels and blocking from the CPU at run time, these two tests are `#[ignore]`d
//! in the suite (CI machines differ) and run by hand on the capture machine's kind; the
//! machine-independent checks (the order setting, old configs, context off = plain SAC) run
//! everywhere.

use maple_agents::context_sac::{ContextSac, ContextSacConfig, ContextSacMetrics};
use maple_agents::sac::{Batch, Sac, SacConfig, SacMetrics};
use maple_agents::sac_core::UpdateOrder;
use maple_core::Rng;
use maple_data::{PoolDims, SequenceBatch};
use maple_nn::Checkpoint;

/// FNV-1a over 32-bit words.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn word(&mut self, w: u32) {
        for b in w.to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn floats(&mut self, v: &[f32]) {
        v.iter().for_each(|x| self.word(x.to_bits()));
    }
}

/// Hash of every tensor of `ck` (names in order, then values).
fn params_hash(ck: &Checkpoint) -> u64 {
    let mut h = Fnv::new();
    for (name, (_, v)) in &ck.tensors {
        name.bytes().for_each(|b| h.word(u32::from(b)));
        h.floats(v);
    }
    h.0
}

fn sac_metrics_words(m: &SacMetrics) -> Vec<f32> {
    vec![m.qf1_loss, m.qf2_loss, m.q1_mean, m.actor_loss, m.alpha, m.alpha_loss, m.entropy]
}

fn context_metrics_words(m: &ContextSacMetrics) -> Vec<f32> {
    vec![
        m.qf1_loss,
        m.qf2_loss,
        m.q1_mean,
        m.target_q_mean,
        m.target_clipped_low,
        m.target_clipped_high,
        m.actor_loss,
        m.alpha,
        m.alpha_loss,
        m.entropy,
        m.valid as f32,
    ]
}

/// `(parameter hash, metric hash)` after three [`Sac`] updates with `cfg` changed by `edit`.
fn sac_run(edit: impl FnOnce(&mut SacConfig)) -> (u64, u64) {
    let mut cfg = SacConfig::new(3, 2);
    cfg.hidden = vec![16, 16];
    cfg.batch_size = 8;
    edit(&mut cfg);
    let mut rng = Rng::new(11);
    let mut sac = Sac::new(cfg, &mut rng).unwrap();
    let mut batch = Batch::new(8, 3, 2);
    let mut data = Rng::new(12);
    let mut u =
        |v: &mut Vec<f32>, k: f32| v.iter_mut().for_each(|x| *x = data.uniform_range(-k, k));
    u(&mut batch.obs, 1.0);
    u(&mut batch.act, 0.9);
    u(&mut batch.rew, 1.0);
    u(&mut batch.next_obs, 1.0);
    batch.done[3] = 1.0;
    let mut mh = Fnv::new();
    for _ in 0..3 {
        let m = sac.update(&batch, &mut rng);
        mh.floats(&sac_metrics_words(&m));
    }
    (params_hash(&sac.checkpoint()), mh.0)
}

/// `(parameter hash, metric hash)` after three [`ContextSac`] updates with `cfg` changed by
/// `edit`.
fn context_run(edit: impl FnOnce(&mut ContextSacConfig)) -> (u64, u64) {
    let mut cfg = ContextSacConfig::new(3, 2);
    (cfg.rnn_hidden, cfg.embed_dim, cfg.batch_rows, cfg.horizon) = (6, 3, 4, 3);
    cfg.actor_hidden = vec![8, 8];
    cfg.critic_hidden = vec![8, 8];
    edit(&mut cfg);
    let mut rng = Rng::new(21);
    let mut agent = ContextSac::new(cfg, &mut rng).unwrap();
    let dims = PoolDims { obs_dim: 3, act_dim: 2, horizon: 3, hidden: 6 };
    let mut b = SequenceBatch::new(dims, 4);
    let mut data = Rng::new(22);
    let mut u =
        |v: &mut Vec<f32>, k: f32| v.iter_mut().for_each(|x| *x = data.uniform_range(-k, k));
    u(&mut b.observations, 1.0);
    u(&mut b.actions, 0.9);
    u(&mut b.last_actions, 0.9);
    u(&mut b.rewards, 1.0);
    u(&mut b.next_observations, 1.0);
    u(&mut b.policy_hidden, 0.5);
    u(&mut b.value_hidden, 0.5);
    b.valid.fill(1.0);
    // Row 1 valid for 2 columns, row 3 for 1; row 0 ends terminal.
    b.valid[3 + 2] = 0.0;
    b.valid[9 + 1] = 0.0;
    b.valid[9 + 2] = 0.0;
    b.terminals[2] = 1.0;
    // Row 2's next observations continue its observations (the reuse path of the next-state
    // actor).
    for t in 0..2 {
        let (o, p) = ((6 + t) * 3, (6 + t + 1) * 3);
        let next: Vec<f32> = b.observations[p..p + 3].to_vec();
        b.next_observations[o..o + 3].copy_from_slice(&next);
    }
    let mut mh = Fnv::new();
    for _ in 0..3 {
        let m = agent.update(&b, &mut rng).unwrap();
        mh.floats(&context_metrics_words(&m));
    }
    (params_hash(&agent.checkpoint()), mh.0)
}

/// `(parameter hash, metric hash)`.
type Hashes = (u64, u64);

fn check(runs: &[(&str, Hashes, Hashes)]) {
    for (what, got, _) in runs {
        println!("{what}: (0x{:016x}, 0x{:016x})", got.0, got.1);
    }
    for (what, got, want) in runs {
        assert_eq!(got, want, "{what}: (parameters, metrics) hashes changed");
    }
}

#[test]
#[ignore = "machine-specific bits (captured on an AVX2, non-AVX-512 AMD EPYC Zen 3): run with `cargo test -p maple-agents --test update_golden -- --ignored` on such a machine when changing the agents"]
fn sac_updates_are_bitwise_unchanged() {
    check(&[("sac", sac_run(|_| {}), (0xc251_f8f8_4217_e405, 0xd5b6_a4c9_38a3_598b))]);
}

#[test]
#[ignore = "machine-specific bits (captured on an AVX2, non-AVX-512 AMD EPYC Zen 3): run with `cargo test -p maple-agents --test update_golden -- --ignored` on such a machine when changing the agents"]
fn context_sac_updates_are_bitwise_unchanged() {
    check(&[
        ("context_sac", context_run(|_| {}), (0x0154_dd0b_72d9_9be4, 0x1ab7_f694_b0f0_a566)),
        (
            "context_sac clipped",
            context_run(|c| c.q_target_bounds = Some((-0.5, 0.8))),
            (0x6740_44bd_9d24_ac5b, 0x4498_d589_c089_1df6),
        ),
        (
            "context_sac frozen",
            context_run(|c| c.freeze_policy_extractor = true),
            (0x5bfc_6805_a395_ee2a, 0x03fa_ce13_62cd_05b7),
        ),
    ]);
}

/// The other update order is a real change: it moves every agent's numbers off the golden ones
/// (and an explicit default order reproduces them).
#[test]
fn the_update_order_setting_is_honoured() {
    let golden = sac_run(|_| {});
    assert_eq!(sac_run(|c| c.update_order = UpdateOrder::CriticActorAlpha), golden);
    assert_ne!(sac_run(|c| c.update_order = UpdateOrder::CriticAlphaActor), golden);
    let golden = context_run(|_| {});
    assert_eq!(context_run(|c| c.update_order = UpdateOrder::CriticAlphaActor), golden);
    assert_ne!(context_run(|c| c.update_order = UpdateOrder::CriticActorAlpha), golden);
}

/// Configs serialised before `update_order` (and `q_target_bounds` / `context`) existed read as
/// today's defaults.
#[test]
fn configs_without_the_new_fields_read_as_the_defaults() {
    let mut v = serde_json::to_value(SacConfig::new(3, 2)).unwrap();
    let m = v.as_object_mut().unwrap();
    m.remove("update_order");
    m.remove("q_target_bounds");
    let old: SacConfig = serde_json::from_value(v).unwrap();
    assert_eq!(old, SacConfig::new(3, 2));
    assert_eq!(old.update_order, UpdateOrder::CriticActorAlpha);
    let mut v = serde_json::to_value(ContextSacConfig::new(3, 2)).unwrap();
    let m = v.as_object_mut().unwrap();
    m.remove("update_order");
    m.remove("context");
    let old: ContextSacConfig = serde_json::from_value(v).unwrap();
    assert_eq!(old, ContextSacConfig::new(3, 2));
    assert_eq!(old.update_order, UpdateOrder::CriticAlphaActor);
    assert!(old.context);
}
