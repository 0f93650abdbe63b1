//! Known-answer, gradient, masking, freeze, determinism, checkpoint and learning tests of the
//! context-aware SAC.

use std::path::Path;

use super::vae::VaeInputs;
use super::*;
use crate::sac_core::UpdateOrder;
use maple_data::{Extractor, PoolDims, SequenceBatch, SequenceEncoder};
use maple_nn::rows::{concat_parts, split_halves};
use maple_nn::{GaussianCache, GaussianHeadConfig, check_gradient};

const S: usize = 2;
const A: usize = 1;

/// A tiny agent: GRU 3, embedding 2, one hidden layer of 5, 2 rows × 2 columns.
fn tiny() -> ContextSacConfig {
    let mut c = ContextSacConfig::new(S, A);
    c.rnn_hidden = 3;
    c.embed_dim = 2;
    c.actor_hidden = vec![5];
    c.critic_hidden = vec![5];
    c.batch_rows = 2;
    c.horizon = 2;
    c
}

fn dims(c: &ContextSacConfig) -> PoolDims {
    PoolDims { obs_dim: c.obs_dim, act_dim: c.act_dim, horizon: c.horizon, hidden: c.rnn_hidden }
}

/// Random windows; row 0 fully valid, row 1 valid = [1, 0] with its padding zeroed; row 0's
/// last step is terminal.
fn batch(c: &ContextSacConfig, rng: &mut Rng) -> SequenceBatch {
    let mut b = SequenceBatch::new(dims(c), c.batch_rows);
    let mut u = |v: &mut Vec<f32>, k: f32| v.iter_mut().for_each(|x| *x = rng.uniform_range(-k, k));
    u(&mut b.observations, 1.0);
    u(&mut b.actions, 0.9);
    u(&mut b.last_actions, 0.9);
    u(&mut b.rewards, 1.0);
    u(&mut b.next_observations, 1.0);
    u(&mut b.policy_hidden, 0.5);
    u(&mut b.value_hidden, 0.5);
    let h = c.horizon;
    b.valid.fill(1.0);
    b.terminals[h - 1] = 1.0;
    for r in 1..b.rows {
        for t in 1..h {
            let o = r * h + t;
            b.valid[o] = 0.0;
            b.rewards[o] = 0.0;
            b.observations[o * S..(o + 1) * S].fill(0.0);
            b.next_observations[o * S..(o + 1) * S].fill(0.0);
            b.actions[o * A..(o + 1) * A].fill(0.0);
            b.last_actions[o * A..(o + 1) * A].fill(0.0);
        }
    }
    b
}

fn draw_noise(ag: &mut ContextSac, b: &SequenceBatch, rng: &mut Rng) {
    let n = b.rows * b.dims.horizon * A;
    rng.fill_normal(&mut ag.sc.eps_next[..n]);
    rng.fill_normal(&mut ag.sc.eps_pi[..n]);
}

// ------------------------------------------------------------ an independent, naive reference

fn get(ar: &ParamArena, name: &str) -> Vec<f64> {
    let e = ar.entry(name).unwrap_or_else(|| panic!("no tensor {name}"));
    ar.view(e.slot).iter().map(|&v| v as f64).collect()
}

fn lin(ar: &ParamArena, name: &str, x: &[f64]) -> Vec<f64> {
    let w = get(ar, &format!("{name}.weight"));
    let b = get(ar, &format!("{name}.bias"));
    (0..b.len())
        .map(|o| b[o] + (0..x.len()).map(|i| w[o * x.len() + i] * x[i]).sum::<f64>())
        .collect()
}

fn mlp(ar: &ParamArena, name: &str, layers: usize, x: &[f64], out_tanh: bool) -> Vec<f64> {
    let mut h = x.to_vec();
    for i in 0..layers {
        h = lin(ar, &format!("{name}.fc{i}"), &h);
        if i + 1 < layers {
            h.iter_mut().for_each(|v| *v = v.max(0.0));
        } else if out_tanh {
            h.iter_mut().for_each(|v| *v = v.tanh());
        }
    }
    h
}

fn sigm(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

fn gru_cell(ar: &ParamArena, name: &str, x: &[f64], h: &[f64]) -> Vec<f64> {
    let hd = h.len();
    let (wi, wh) = (get(ar, &format!("{name}.weight_ih")), get(ar, &format!("{name}.weight_hh")));
    let (bi, bh) = (get(ar, &format!("{name}.bias_ih")), get(ar, &format!("{name}.bias_hh")));
    let gi = |k: usize| bi[k] + (0..x.len()).map(|i| wi[k * x.len() + i] * x[i]).sum::<f64>();
    let gh = |k: usize| bh[k] + (0..hd).map(|i| wh[k * hd + i] * h[i]).sum::<f64>();
    (0..hd)
        .map(|j| {
            let r = sigm(gi(j) + gh(j));
            let z = sigm(gi(hd + j) + gh(hd + j));
            let n = (gi(2 * hd + j) + r * gh(2 * hd + j)).tanh();
            (1.0 - z) * n + z * h[j]
        })
        .collect()
}

/// `(z_t, z_{t+1})` per valid (row, t), row-major, for one extractor.
fn naive_embeddings(
    ar: &ParamArena,
    side: &str,
    b: &SequenceBatch,
    hidden: &[f32],
) -> Vec<(usize, Vec<f64>, Vec<f64>)> {
    let (h, hd) = (b.dims.horizon, b.dims.hidden);
    let mut out = Vec::new();
    for r in 0..b.rows {
        let len = (0..h).filter(|&t| b.valid[r * h + t] > 0.0).count();
        let mut st: Vec<f64> = hidden[r * hd..(r + 1) * hd].iter().map(|&v| v as f64).collect();
        let mut hs = Vec::new();
        for t in 0..len {
            let o = r * h + t;
            let x: Vec<f64> = b.observations[o * S..(o + 1) * S]
                .iter()
                .chain(&b.last_actions[o * A..(o + 1) * A])
                .map(|&v| v as f64)
                .collect();
            st = gru_cell(ar, &format!("{side}_gru"), &x, &st);
            hs.push(st.clone());
        }
        let o = r * h + len - 1;
        let x: Vec<f64> = b.next_observations[o * S..(o + 1) * S]
            .iter()
            .chain(&b.actions[o * A..(o + 1) * A])
            .map(|&v| v as f64)
            .collect();
        hs.push(gru_cell(ar, &format!("{side}_gru"), &x, &st));
        for t in 0..len {
            let emb = |hh: &[f64]| mlp(ar, &format!("{side}_embed"), 1, hh, true);
            out.push((r * h + t, emb(&hs[t]), emb(&hs[t + 1])));
        }
    }
    out
}

fn f64s(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| v as f64).collect()
}

/// Tanh-Gaussian sample and log-prob with the official clips.
fn naive_sample(
    ar: &ParamArena,
    layers: usize,
    z: &[f64],
    s: &[f64],
    eps: &[f32],
    head: GaussianHeadConfig,
) -> (Vec<f64>, f64) {
    let inp: Vec<f64> = z.iter().chain(s).copied().collect();
    let out = mlp(ar, "actor", layers, &inp, false);
    let (mut act, mut lp) = (Vec::new(), 0.0);
    for j in 0..A {
        let mut mu = out[j];
        if let Some(c) = head.mean_clip {
            mu = mu.clamp(-c as f64, c as f64);
        }
        let ls = out[A + j].clamp(head.log_std_min as f64, head.log_std_max as f64);
        let e = eps[j] as f64;
        let u = mu + ls.exp() * e;
        let a = u.tanh();
        lp += -0.5 * e * e - ls - 0.5 * (2.0 * std::f64::consts::PI).ln() - (1.0 - a * a).ln();
        act.push(a);
    }
    (act, lp)
}

fn naive_q(ar: &ParamArena, j: usize, layers: usize, z: &[f64], s: &[f64], a: &[f64]) -> f64 {
    let inp: Vec<f64> = z.iter().chain(s).chain(a).copied().collect();
    mlp(ar, &format!("q{}", j + 1), layers, &inp, false)[0]
}

#[test]
fn masked_losses_match_a_naive_reference() {
    let cfg = ContextSacConfig { q_target_bounds: Some((-30.0, 30.0)), ..tiny() };
    let mut rng = Rng::new(11);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let b = batch(&cfg, &mut rng);
    draw_noise(&mut ag, &b, &mut rng);
    let (eps_next, eps_pi) = (ag.sc.eps_next.clone(), ag.sc.eps_pi.clone());
    let (p0, v0, t0, alpha0) =
        (ag.policy.clone(), ag.value.clone(), ag.target.clone(), ag.alpha() as f64);
    let m = ag.update_with_noise(&b);
    let v1 = ag.value.clone();
    let l = cfg.actor_hidden.len() + 1;
    let lq = cfg.critic_hidden.len() + 1;

    let zp = naive_embeddings(&p0, "policy", &b, &b.policy_hidden);
    let zv = naive_embeddings(&v0, "value", &b, &b.value_hidden);
    assert_eq!(zp.len(), 3, "three valid entries");
    let nv = zp.len() as f64;
    let (mut l1, mut l2, mut ymean, mut logp_sum) = (0.0, 0.0, 0.0, 0.0);
    let (mut low, mut high) = (0.0, 0.0);
    let mut samples = Vec::new();
    for ((i, zpt, zpn), (_, zvt, zvn)) in zp.iter().zip(&zv) {
        let i = *i;
        let s = f64s(&b.observations[i * S..(i + 1) * S]);
        let s2 = f64s(&b.next_observations[i * S..(i + 1) * S]);
        let a = f64s(&b.actions[i * A..(i + 1) * A]);
        let (a2, lp2) = naive_sample(&p0, l, zpn, &s2, &eps_next[i * A..(i + 1) * A], cfg.head);
        let qn = naive_q(&t0, 0, lq, zvn, &s2, &a2).min(naive_q(&t0, 1, lq, zvn, &s2, &a2));
        let raw = b.rewards[i] as f64 + 0.99 * (1.0 - b.terminals[i] as f64) * (qn - alpha0 * lp2);
        low += f64::from(u8::from(raw < -30.0)) / nv;
        high += f64::from(u8::from(raw > 30.0)) / nv;
        let y = raw.clamp(-30.0, 30.0);
        ymean += y / nv;
        l1 += (naive_q(&v0, 0, lq, zvt, &s, &a) - y).powi(2) / nv;
        l2 += (naive_q(&v0, 1, lq, zvt, &s, &a) - y).powi(2) / nv;
        let (ap, lp) = naive_sample(&p0, l, zpt, &s, &eps_pi[i * A..(i + 1) * A], cfg.head);
        logp_sum += lp;
        samples.push((zvt.clone(), s, ap, lp));
    }
    let alpha_loss = -alpha0.ln() * (logp_sum / nv + cfg.target_entropy as f64);
    let alpha1 = m.alpha as f64;
    let actor_loss: f64 = samples
        .iter()
        .map(|(zvt, s, ap, lp)| {
            let q = naive_q(&v1, 0, lq, zvt, s, ap).min(naive_q(&v1, 1, lq, zvt, s, ap));
            (alpha1 * lp - q) / nv
        })
        .sum();
    let close = |got: f32, want: f64, what: &str| {
        assert!(
            (got as f64 - want).abs() <= 1e-4 * (1.0 + want.abs()),
            "{what}: got {got}, want {want}"
        );
    };
    close(m.qf1_loss, l1, "qf1_loss");
    close(m.qf2_loss, l2, "qf2_loss");
    close(m.target_q_mean, ymean, "target_q_mean");
    close(m.target_clipped_low, low, "target_clipped_low");
    close(m.target_clipped_high, high, "target_clipped_high");
    close(m.entropy, -logp_sum / nv, "entropy");
    // α init 1 ⇒ log α = 0 ⇒ L_α = 0 exactly; its gradient moved α by one Adam step (lr).
    close(m.alpha_loss, alpha_loss, "alpha_loss");
    assert!((alpha1.ln().abs() - 3e-4).abs() < 1e-6, "one Adam step on log α: {alpha1}");
    close(m.actor_loss, actor_loss, "actor_loss");
    assert_eq!(m.valid, 3);
    // Only the critic part of the target moved (Polyak), by τ towards the updated critics.
    let c = ag.nets.critic_start;
    assert_eq!(&ag.target.data[..c], &t0.data[..c]);
    for k in c..ag.target.len() {
        let want = 0.995 * t0.data[k] + 0.005 * v1.data[k];
        assert!((ag.target.data[k] - want).abs() < 1e-6);
    }
}

fn value_indices(ag: &ContextSac) -> Vec<usize> {
    let mut idx = Vec::new();
    for (name, picks) in [
        ("value_gru.weight_ih", &[0usize, 4, 11, 20][..]),
        ("value_gru.weight_hh", &[1, 7, 15, 26]),
        ("value_gru.bias_hh", &[2, 5, 8]),
        ("value_gru.bias_ih", &[0, 6]),
        ("value_embed.fc0.weight", &[0, 5]),
        ("q1.fc0.weight", &[3, 9]),
        ("q2.fc1.bias", &[0]),
        ("q2.fc0.bias", &[2]),
    ] {
        let e = ag.value.entry(name).unwrap();
        idx.extend(picks.iter().map(|&k| e.slot.offset + k));
    }
    idx
}

fn policy_indices(ag: &ContextSac) -> Vec<usize> {
    let mut idx = Vec::new();
    for (name, picks) in [
        ("policy_gru.weight_ih", &[0usize, 4, 11, 20][..]),
        ("policy_gru.weight_hh", &[1, 7, 15, 26]),
        ("policy_gru.bias_ih", &[3, 8]),
        ("policy_embed.fc0.weight", &[1, 4]),
        ("policy_embed.fc0.bias", &[0]),
        ("actor.fc0.weight", &[2, 7]),
        ("actor.fc1.weight", &[0, 6]),
        ("actor.fc1.bias", &[1]),
    ] {
        let e = ag.policy.entry(name).unwrap();
        idx.extend(picks.iter().map(|&k| e.slot.offset + k));
    }
    idx
}

fn value_arena(ag: &mut ContextSac) -> &mut ParamArena {
    &mut ag.value
}
fn policy_arena(ag: &mut ContextSac) -> &mut ParamArena {
    &mut ag.policy
}
fn value_vae(ag: &mut ContextSac) -> &mut ParamArena {
    &mut ag.vae.as_mut().unwrap().value.arena
}
fn policy_vae(ag: &mut ContextSac) -> &mut ParamArena {
    &mut ag.vae.as_mut().unwrap().policy.arena
}

/// `loss`'s gradient in the arena `params` picks (at `idx`, or everywhere) against
/// finite differences; returns how many of the checked entries are clearly non-zero.
fn fd_passes(
    ag: &mut ContextSac,
    params: fn(&mut ContextSac) -> &mut ParamArena,
    idx: Option<&[usize]>,
    loss: &dyn Fn(&mut ContextSac) -> f64,
) -> usize {
    loss(ag);
    let (mut x, analytic) = (params(ag).data.clone(), params(ag).grad.clone());
    let res = check_gradient(
        &mut x,
        &analytic,
        |x| {
            params(ag).data.copy_from_slice(x);
            loss(ag)
        },
        3e-3,
        idx,
        1e-3,
    );
    assert!(res.passes(2e-4, 2e-2), "{res:?}");
    res.pairs.iter().filter(|p| p.0.abs() > 1e-4).count()
}

#[test]
fn critic_gradient_matches_finite_differences() {
    let cfg = tiny();
    let mut rng = Rng::new(5);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let b = batch(&cfg, &mut rng);
    draw_noise(&mut ag, &b, &mut rng);
    ag.forward_extractors(&b);
    ag.compute_target();
    let loss = |ag: &mut ContextSac| {
        ag.forward_extractors(&b);
        let (l1, l2, _) = ag.critic_backward();
        0.5 * (l1 as f64 + l2 as f64)
    };
    let idx = value_indices(&ag);
    assert!(fd_passes(&mut ag, value_arena, Some(&idx), &loss) >= idx.len() / 2);
}

#[test]
fn actor_gradient_matches_finite_differences() {
    let cfg = tiny();
    let mut rng = Rng::new(6);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let b = batch(&cfg, &mut rng);
    draw_noise(&mut ag, &b, &mut rng);
    let loss = |ag: &mut ContextSac| {
        ag.forward_extractors(&b);
        ag.policy_sample(false);
        ag.actor_backward() as f64
    };
    let idx = policy_indices(&ag);
    assert!(fd_passes(&mut ag, policy_arena, Some(&idx), &loss) >= idx.len() / 2);
}

/// Overwrites every padding entry of `b` with large garbage.
fn garbage_padding(b: &mut SequenceBatch, rng: &mut Rng) {
    let h = b.dims.horizon;
    for o in 0..b.rows * h {
        if b.valid[o] > 0.0 {
            continue;
        }
        let mut g = || rng.uniform_range(-50.0, 50.0);
        b.rewards[o] = g();
        b.terminals[o] = 1.0;
        for k in 0..S {
            b.observations[o * S + k] = g();
            b.next_observations[o * S + k] = g();
        }
        for k in 0..A {
            b.actions[o * A + k] = g();
            b.last_actions[o * A + k] = g();
        }
    }
}

#[test]
fn padding_contributes_exactly_zero_gradient() {
    let cfg = tiny();
    let mut rng = Rng::new(8);
    let b = batch(&cfg, &mut rng);
    let mut b2 = b.clone();
    garbage_padding(&mut b2, &mut rng);
    let grads = |b: &SequenceBatch| {
        let mut ag = ContextSac::new(cfg.clone(), &mut Rng::new(1)).unwrap();
        draw_noise(&mut ag, b, &mut Rng::new(2));
        ag.forward_extractors(b);
        let (y, _, _) = ag.compute_target();
        let (l1, l2, q) = ag.critic_backward();
        let vg = ag.value.grad.clone();
        ag.policy_sample(false);
        let la = ag.actor_backward();
        (vg, ag.policy.grad.clone(), [y, l1, l2, q, la])
    };
    let (v1, p1, m1) = grads(&b);
    let (v2, p2, m2) = grads(&b2);
    assert!(v1.iter().any(|&g| g != 0.0) && p1.iter().any(|&g| g != 0.0));
    assert_eq!(m1, m2);
    assert_eq!(v1, v2, "value gradients changed with the padding");
    assert_eq!(p1, p2, "policy gradients changed with the padding");
    // And a whole update is unaffected.
    let run = |b: &SequenceBatch| {
        let mut ag = ContextSac::new(cfg.clone(), &mut Rng::new(1)).unwrap();
        let m = ag.update(b, &mut Rng::new(2)).unwrap();
        (m, ag.policy.data.clone(), ag.value.data.clone())
    };
    assert_eq!(run(&b), run(&b2));
}

#[test]
fn frozen_policy_extractor_stays_bitwise_unchanged() {
    let cfg = ContextSacConfig { freeze_policy_extractor: true, ..tiny() };
    let mut rng = Rng::new(3);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let (p0, v0) = (ag.policy.data.clone(), ag.value.data.clone());
    for _ in 0..5 {
        let b = batch(&cfg, &mut rng);
        ag.update(&b, &mut rng).unwrap();
    }
    let k = ag.nets.actor_start;
    let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&ag.policy.data[..k]), bits(&p0[..k]), "policy GRU/embedding moved");
    assert_ne!(&ag.policy.data[k..], &p0[k..], "the actor should still learn");
    let g = ag.value.entry("value_gru.weight_hh").unwrap().slot;
    assert_ne!(g.of(&ag.value.data), g.of(&v0), "the value GRU should still learn");
    // Not frozen: the policy GRU moves.
    let mut ag2 = ContextSac::new(tiny(), &mut Rng::new(3)).unwrap();
    let b = batch(&cfg, &mut rng);
    ag2.update(&b, &mut rng).unwrap();
    assert_ne!(&ag2.policy.data[..k], &p0[..k]);
}

#[test]
fn same_seed_same_updates_and_actions() {
    let run = || {
        let cfg = tiny();
        let mut rng = Rng::new(42);
        let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
        let mut ms = Vec::new();
        for _ in 0..4 {
            let b = batch(&cfg, &mut rng);
            ms.push(ag.update(&b, &mut rng).unwrap());
        }
        let (a, h) =
            ag.act(&[0.3, -0.2, 0.1, 0.0], &[0.5, -0.5], &[0.0; 2], &[0.0; 6], 2, false, &mut rng);
        (ms, ag.policy.data.clone(), ag.value.data.clone(), ag.target.data.clone(), a, h)
    };
    assert_eq!(run(), run());
}

#[test]
fn save_load_round_trip() {
    let cfg = ContextSacConfig { freeze_policy_extractor: true, ..tiny() };
    let mut rng = Rng::new(9);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    for _ in 0..3 {
        let b = batch(&cfg, &mut rng);
        ag.update(&b, &mut rng).unwrap();
    }
    let dir = std::env::temp_dir().join(format!("maple-context-sac-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("agent.safetensors");
    ag.save(&path).unwrap();
    let back = ContextSac::load(&path).unwrap();
    assert_eq!(back.config(), &cfg);
    assert_eq!(back.policy.data, ag.policy.data);
    assert_eq!(back.value.data, ag.value.data);
    assert_eq!(back.target.data, ag.target.data);
    assert_eq!(back.alpha(), ag.alpha());
    assert_eq!(back.updates(), 3);
    let obs = [0.1, 0.2];
    let h = [0.1, -0.1, 0.2];
    assert_eq!(
        back.act(&obs, &[0.3], &[0.0; 1], &h, 1, true, &mut Rng::new(0)),
        ag.act(&obs, &[0.3], &[0.0; 1], &h, 1, true, &mut Rng::new(0))
    );
    std::fs::remove_dir_all(&dir).ok();
    assert!(ContextSac::load(&dir.join("missing.safetensors")).is_err());
}

#[test]
fn bad_configs_and_batches_are_refused() {
    for f in [
        |c: &mut ContextSacConfig| c.horizon = 0,
        |c: &mut ContextSacConfig| c.gamma = 1.0,
        |c: &mut ContextSacConfig| c.actor_hidden = vec![],
        |c: &mut ContextSacConfig| c.q_target_bounds = Some((1.0, -1.0)),
        |c: &mut ContextSacConfig| c.head.log_std_min = 3.0,
    ] {
        let mut c = tiny();
        f(&mut c);
        assert!(matches!(
            ContextSac::new(c, &mut Rng::new(0)),
            Err(ContextSacError::Config { .. })
        ));
    }
    let cfg = tiny();
    let mut rng = Rng::new(0);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let mut b = batch(&cfg, &mut rng);
    b.valid[2] = 0.0;
    b.valid[3] = 1.0; // row 1 = [0, 1]: not a prefix
    assert!(matches!(ag.update(&b, &mut rng), Err(ContextSacError::Batch { what: "valid", .. })));
    b.valid.fill(0.0);
    assert!(ag.update(&b, &mut rng).is_err());
    let wrong = SequenceBatch::new(PoolDims { hidden: 4, ..dims(&cfg) }, 2);
    assert!(matches!(
        ag.update(&wrong, &mut rng),
        Err(ContextSacError::Batch { what: "dims", .. })
    ));
    let long = SequenceBatch::new(PoolDims { horizon: 3, ..dims(&cfg) }, 2);
    assert!(ag.update(&long, &mut rng).is_err());
    let bounds = q_target_bounds(-1.0, 2.0, 20.0, 0.25, 1.0, 0.99);
    assert!((bounds.0 + 600.0).abs() < 1e-3 && (bounds.1 - 200.0).abs() < 1e-3, "{bounds:?}");
}

#[test]
fn acting_matches_the_training_forward_and_the_encoder() {
    // MAPLE's extractor input (s, a_{t−1}), then VariBAD's (s, a_{t−1}, r_{t−1}).
    for reward_input in [false, true] {
        acting_matches_training_and_encoder(reward_input);
    }
}

fn acting_matches_training_and_encoder(reward_input: bool) {
    // One row, two steps from a stored state: act() twice must reproduce the update's
    // sequence states, and the refresh encoder the same states from zero.
    let cfg = ContextSacConfig { reward_input, ..tiny() };
    let mut rng = Rng::new(4);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let mut b = batch(&cfg, &mut rng);
    b.valid.fill(1.0);
    b.policy_hidden.fill(0.0);
    rng.fill_normal(&mut b.last_rewards);
    ag.forward_extractors(&b);
    let hd = cfg.rnn_hidden;
    let r = &b.last_rewards;
    let (_, h1) =
        ag.act(&b.observations[..S], &b.last_actions[..A], &r[..1], &[0.0; 3], 1, true, &mut rng);
    let (_, h2) = ag.act(
        &b.observations[S..2 * S],
        &b.last_actions[A..2 * A],
        &r[1..2],
        &h1,
        1,
        true,
        &mut rng,
    );
    // The previous reward moves the state exactly when the extractors read it.
    let (_, h1_other) =
        ag.act(&b.observations[..S], &b.last_actions[..A], &[9.0], &[0.0; 3], 1, true, &mut rng);
    assert_eq!(h1_other != h1, reward_input);
    let near = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
    assert!(near(&h1, &ag.sc.win.y_p[..hd]), "{h1:?} vs {:?}", &ag.sc.win.y_p[..hd]);
    assert!(near(&h2, &ag.sc.win.y_p[hd..2 * hd]));
    let x: Vec<f32> = (0..2)
        .flat_map(|t| {
            b.observations[t * S..(t + 1) * S]
                .iter()
                .chain(&b.last_actions[t * A..(t + 1) * A])
                .chain(&b.last_rewards[t..t + 1])
                .copied()
                .collect::<Vec<_>>()
        })
        .collect();
    let mut out = vec![0.0; 2 * hd];
    ag.encoder(Extractor::Policy).encode(&x, &[2], 1, 2, &mut out);
    assert!(near(&out[..hd], &h1));
    assert!(near(&out[hd..], &h2));
}

#[test]
fn acting_in_blocks_matches_rows_alone_and_does_not_depend_on_threads() {
    // 600 rows = two full blocks and a partial one; sampled and deterministic actions.
    let cfg = tiny();
    let mut rng = Rng::new(9);
    let ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let (n, hd) = (2 * ACT_BLOCK_ROWS + 88, cfg.rnn_hidden);
    let mut draw = |len: usize| (0..len).map(|_| rng.normal()).collect::<Vec<f32>>();
    let (obs, last, h) = (draw(n * S), draw(n * A), draw(n * hd));
    let act_on = |threads: usize, deterministic: bool| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut sc = ag.act_scratch(n);
            let (mut a, mut hn) = (vec![0.0; n * A], vec![0.0; n * hd]);
            let mut noise = Rng::new(3);
            ag.act_into(
                &obs,
                &last,
                &vec![0.0; n],
                &h,
                n,
                deterministic,
                &mut noise,
                &mut sc,
                &mut a,
                &mut hn,
            );
            (a, hn, sc.log_probs()[..n].to_vec())
        })
    };
    for deterministic in [false, true] {
        let one = act_on(1, deterministic);
        assert_eq!(one, act_on(2, deterministic), "deterministic = {deterministic}");
        assert_eq!(one, act_on(3, deterministic), "deterministic = {deterministic}");
    }
    // Row by row (deterministic: no draws to line up), equal up to rounding.
    let (a_all, h_all, lp_all) = act_on(2, true);
    for r in [0, 1, ACT_BLOCK_ROWS - 1, ACT_BLOCK_ROWS, n - 1] {
        let (a, hn) = ag.act(
            &obs[r * S..(r + 1) * S],
            &last[r * A..(r + 1) * A],
            &[0.0; 1],
            &h[r * hd..(r + 1) * hd],
            1,
            true,
            &mut rng,
        );
        let near = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(u, v)| (u - v).abs() < 1e-5);
        assert!(near(&a, &a_all[r * A..(r + 1) * A]), "row {r}");
        assert!(near(&hn, &h_all[r * hd..(r + 1) * hd]), "row {r}");
        assert!(lp_all[r].is_finite());
    }
}

/// A two-context task whose context is visible only in an earlier transition: step 0 shows
/// `s_0 = c ∈ {−1, +1}` (reward 0), step 1 shows `s_1 = 0` and pays `r_1 = c·a_1` (terminal).
/// The data's actions are uniform; a policy must carry `c` through its GRU to earn `≈ 1`.
#[test]
fn learns_a_context_only_visible_through_history() {
    let mut cfg = ContextSacConfig::new(1, 1);
    cfg.rnn_hidden = 8;
    cfg.embed_dim = 4;
    cfg.actor_hidden = vec![32, 32];
    cfg.critic_hidden = vec![32, 32];
    cfg.batch_rows = 32;
    cfg.horizon = 2;
    cfg.target_entropy = -1.0;
    (cfg.actor_lr, cfg.critic_lr, cfg.alpha_lr) = (3e-3, 3e-3, 3e-3);
    let mut rng = Rng::new(0);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let mut b = SequenceBatch::new(dims(&cfg), 32);
    b.valid.fill(1.0);
    let policy_score = |ag: &ContextSac| {
        let mut worst = f32::INFINITY;
        for c in [-1.0f32, 1.0] {
            let mut r = Rng::new(0);
            let (a0, h1) = ag.act(&[c], &[0.0], &[0.0; 1], &[0.0; 8], 1, true, &mut r);
            let (a1, _) = ag.act(&[0.0], &a0, &[0.0; 1], &h1, 1, true, &mut r);
            worst = worst.min(c * a1[0]);
        }
        worst
    };
    let before = policy_score(&ag);
    for _ in 0..1500 {
        for r in 0..32 {
            let c = if rng.below(2) == 0 { -1.0 } else { 1.0 };
            let (a0, a1) = (rng.uniform_range(-1.0, 1.0), rng.uniform_range(-1.0, 1.0));
            b.observations[2 * r] = c;
            b.observations[2 * r + 1] = 0.0;
            b.actions[2 * r] = a0;
            b.actions[2 * r + 1] = a1;
            b.last_actions[2 * r] = 0.0;
            b.last_actions[2 * r + 1] = a0;
            b.next_observations[2 * r] = 0.0;
            b.next_observations[2 * r + 1] = 0.0;
            b.rewards[2 * r] = 0.0;
            b.rewards[2 * r + 1] = c * a1;
            b.terminals[2 * r] = 0.0;
            b.terminals[2 * r + 1] = 1.0;
        }
        ag.update(&b, &mut rng).unwrap();
    }
    let after = policy_score(&ag);
    assert!(after > 0.8, "worst-context reward {before} → {after}");
}

#[test]
fn encoder_blocks_of_rows_match_rows_encoded_alone() {
    // 131 rows are split into two blocks of 65 and 66 rows encoded in parallel: every row
    // must equal that row encoded alone.
    let cfg = tiny();
    let ag = ContextSac::new(cfg.clone(), &mut Rng::new(3)).unwrap();
    let (b, t, inw, hd) = (131, 4, S + A + 1, cfg.rnn_hidden);
    let mut rng = Rng::new(9);
    let x: Vec<f32> = (0..b * t * inw).map(|_| rng.normal()).collect();
    let mut all = vec![0.0; b * t * hd];
    ag.encoder(Extractor::Value).encode(&x, &vec![t; b], b, t, &mut all);
    for r in [0, 64, 65, 130] {
        let mut one = vec![0.0; t * hd];
        ag.encoder(Extractor::Value).encode(
            &x[r * t * inw..(r + 1) * t * inw],
            &[t],
            1,
            t,
            &mut one,
        );
        let got = &all[r * t * hd..(r + 1) * t * hd];
        assert!(got.iter().zip(&one).all(|(u, v)| (u - v).abs() < 1e-6), "row {r}");
        assert!(got.iter().any(|&v| v != 0.0));
    }
}

#[test]
fn next_state_actor_outputs_reuse_the_next_columns_and_match_a_direct_forward() {
    // Consistent windows (s′_t = s_{t+1} inside each valid prefix): only each row's last valid
    // column runs the actor again; every reused output equals a direct forward.
    let mut cfg = tiny();
    (cfg.batch_rows, cfg.horizon) = (3, 4);
    let mut rng = Rng::new(21);
    let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
    let mut b = batch(&cfg, &mut rng);
    let h = cfg.horizon;
    b.valid.fill(1.0);
    b.valid[h + 2..2 * h].fill(0.0); // row 1: two valid columns
    for r in 0..b.rows {
        for t in 0..h - 1 {
            let (o, nx) = (r * h + t, r * h + t + 1);
            let next = b.observations[nx * S..(nx + 1) * S].to_vec();
            b.next_observations[o * S..(o + 1) * S].copy_from_slice(&next);
        }
    }
    draw_noise(&mut ag, &b, &mut rng);
    ag.forward_extractors(&b);
    ag.actor_forward_next();
    assert_eq!(ag.sc.extra, vec![h - 1, h + 1, h + 2 + h - 1], "one extra per row");
    let n = ag.sc.vidx.len();
    let (e, a) = (cfg.embed_dim, A);
    let mut inp = vec![0.0; n * (e + S)];
    concat_parts(&[(&ag.sc.zpn, e), (&ag.sc.next_c, S)], n, &mut inp);
    let mut cache = ag.nets.actor.cache(n);
    let out = ag.nets.actor.forward(&ag.policy.data, &inp, n, &mut cache).to_vec();
    for i in 0..n {
        for j in 0..a {
            let (m, l) = (out[i * 2 * a + j], out[i * 2 * a + a + j]);
            assert!((ag.sc.mean_n[i * a + j] - m).abs() < 1e-6, "entry {i}");
            assert!((ag.sc.log_std_n[i * a + j] - l).abs() < 1e-6, "entry {i}");
        }
    }
    // Inconsistent windows (the other tests' random s′) reuse nothing.
    let b2 = batch(&cfg, &mut rng);
    ag.forward_extractors(&b2);
    ag.actor_forward_next();
    assert_eq!(ag.sc.extra.len(), ag.sc.vidx.len());
}

/// Bounds narrower than every target clip every valid entry to one side: the two shares add up
/// to one, and the clipped mean lies inside the bounds; without bounds nothing is clipped.
#[test]
fn target_clip_shares_count_the_clipped_entries() {
    let tight = ContextSacConfig { q_target_bounds: Some((-1e-6, 1e-6)), ..tiny() };
    for (cfg, clipped) in [(tight, 1.0), (tiny(), 0.0)] {
        let mut rng = Rng::new(12);
        let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
        let b = batch(&cfg, &mut rng);
        draw_noise(&mut ag, &b, &mut rng);
        let m = ag.update_with_noise(&b);
        assert_eq!(m.target_clipped_low + m.target_clipped_high, clipped);
        if clipped > 0.0 {
            assert!(m.target_q_mean.abs() <= 1e-6, "{}", m.target_q_mean);
        }
    }
}

/// The contexts the acting path reads out (Appendix F.5's `z`) are the policy extractor's
/// embedding of the new hidden states (to rounding: `policy_context` runs all rows in one
/// product, acting runs blocks), for deterministic and sampled actions, over more rows than one
/// acting block; the same rows acted on alone read out the same contexts (to rounding: a block
/// of another size takes other product kernels).
#[test]
fn acting_reads_out_the_contexts() {
    let cfg = tiny();
    let ag = ContextSac::new(cfg.clone(), &mut Rng::new(9)).unwrap();
    let n = ACT_BLOCK_ROWS + 44;
    let (e, hd) = (cfg.embed_dim, cfg.rnn_hidden);
    let mut rng = Rng::new(10);
    let mut draw = |k: usize| (0..k).map(|_| rng.normal()).collect::<Vec<f32>>();
    let (obs, last, hid) = (draw(n * S), draw(n * A), draw(n * hd));
    for det in [true, false] {
        let mut sc = ag.act_scratch(n);
        let (mut act, mut h) = (vec![0.0; n * A], vec![0.0; n * hd]);
        ag.act_into(
            &obs,
            &last,
            &vec![0.0; n],
            &hid,
            n,
            det,
            &mut Rng::new(1),
            &mut sc,
            &mut act,
            &mut h,
        );
        let z = ag.policy_context(&h, n);
        let read = &sc.contexts()[..n * e];
        for (x, y) in read.iter().zip(&z) {
            assert!((x - y).abs() <= 1e-6 * (1.0 + y.abs()), "deterministic {det}: {x} vs {y}");
        }
        assert!(z.iter().any(|&v| v != 0.0));
        let mut one = ag.act_scratch(3);
        let (mut a3, mut h3) = (vec![0.0; 3 * A], vec![0.0; 3 * hd]);
        ag.act_into(
            &obs,
            &last,
            &[0.0; 3],
            &hid,
            3,
            det,
            &mut Rng::new(1),
            &mut one,
            &mut a3,
            &mut h3,
        );
        for (x, y) in one.contexts()[..3 * e].iter().zip(&read[..3 * e]) {
            assert!((x - y).abs() <= 1e-6 * (1.0 + y.abs()), "3 rows alone: {x} vs {y}");
        }
    }
}

// ------------------------------------------------------------ the context off is plain SAC

/// `|x − y| ≤ tol · max(1, |x|, |y|)` for every pair, else a panic naming `what`, the index
/// and the values. Returns the largest relative difference seen.
fn close(what: &str, x: &[f32], y: &[f32], tol: f32) -> f32 {
    assert_eq!(x.len(), y.len(), "{what}: lengths");
    let mut worst = 0.0f32;
    for (i, (&u, &v)) in x.iter().zip(y).enumerate() {
        let d = (u - v).abs() / u.abs().max(v.abs()).max(1.0);
        assert!(d <= tol, "{what}[{i}]: {u} vs {v} (relative {d:e} > {tol:e})");
        worst = worst.max(d);
    }
    worst
}

/// [`ContextSac`] with [`ContextSacConfig::context`] off is the plain [`crate::sac::Sac`]: on
/// the same transitions (a one-column window per transition, every entry valid), the same
/// parameters (the test copies the context agent's actor, critics and targets into the SAC
/// through its checkpoint, since the two agents initialise their networks in different orders
/// and arenas) and the same noise (both draw the next-state normals, then the current-state
/// normals, from the same generator), three updates give the same losses and the same updated
/// actor, critics, targets and `log α`, for both [`UpdateOrder`]s (set alike in both agents),
/// to a relative 1e-5 (`|x − y| ≤ 1e-5 · max(1, |x|, |y|)`), not bitwise: `ContextSac`'s critic
/// objective is `½(L1 + L2)` (per-critic gradient `(Q − y)/N`) where `Sac`'s is `L_j` per
/// critic (`2(Q − y)/N`, which Adam's normalisation makes equal up to its ε), and it reduces
/// its batch means in `f64` where `Sac` sums in `f32`. Its extractors stay bitwise unchanged.
#[test]
fn context_off_matches_plain_sac() {
    use crate::sac::{Batch, Sac, SacConfig};
    let (s, a, rows) = (3usize, 2usize, 16usize);
    for order in [UpdateOrder::CriticActorAlpha, UpdateOrder::CriticAlphaActor] {
        let mut scfg = SacConfig::new(s, a);
        scfg.hidden = vec![16, 16];
        scfg.batch_size = rows;
        scfg.update_order = order;
        let mut ccfg = ContextSacConfig::new(s, a);
        (ccfg.rnn_hidden, ccfg.embed_dim, ccfg.batch_rows, ccfg.horizon) = (4, 3, rows, 1);
        ccfg.actor_hidden = scfg.hidden.clone();
        ccfg.critic_hidden = scfg.hidden.clone();
        ccfg.head = GaussianHeadConfig {
            log_std_min: scfg.log_std_min,
            log_std_max: scfg.log_std_max,
            mean_clip: None,
        };
        ccfg.target_entropy = scfg.target_entropy();
        ccfg.update_order = order;
        ccfg.context = false;
        let mut ctx = ContextSac::new(ccfg, &mut Rng::new(1)).unwrap();
        // The SAC's tensors from the context agent's: actor.* ← policy actor.*,
        // critic{j}.q.* ← value q{j}.*, target{j}.q.* ← target q{j}.*.
        let mut ck = Sac::new(scfg, &mut Rng::new(2)).unwrap().checkpoint();
        for (name, (_, v)) in ck.tensors.iter_mut() {
            let (arena, local) = if name.starts_with("actor.") {
                (&ctx.policy, name.clone())
            } else if let Some(rest) = name.strip_prefix("critic") {
                (&ctx.value, format!("q{}", rest.replacen(".q.", ".", 1)))
            } else if let Some(rest) = name.strip_prefix("target") {
                (&ctx.target, format!("q{}", rest.replacen(".q.", ".", 1)))
            } else {
                assert_eq!(name, "log_alpha");
                assert_eq!(v[0].to_bits(), ctx.log_alpha.to_bits());
                continue;
            };
            let e = arena.entry(&local).unwrap_or_else(|| panic!("no {local} for {name}"));
            v.copy_from_slice(arena.view(e.slot));
        }
        let mut sac =
            Sac::from_checkpoint(&ck, Path::new("context_off_matches_plain_sac")).unwrap();
        // The same transitions as a batch and as one-column windows.
        let mut data = Rng::new(3);
        let mut batch = Batch::new(rows, s, a);
        let mut u = |v: &mut Vec<f32>, k: f32| {
            v.iter_mut().for_each(|x| *x = data.uniform_range(-k, k));
        };
        u(&mut batch.obs, 1.0);
        u(&mut batch.act, 0.9);
        u(&mut batch.rew, 1.0);
        u(&mut batch.next_obs, 1.0);
        batch.done[5] = 1.0;
        let dims = PoolDims { obs_dim: s, act_dim: a, horizon: 1, hidden: 4 };
        let mut win = SequenceBatch::new(dims, rows);
        win.observations.copy_from_slice(&batch.obs);
        win.actions.copy_from_slice(&batch.act);
        win.rewards.copy_from_slice(&batch.rew);
        win.next_observations.copy_from_slice(&batch.next_obs);
        win.terminals.copy_from_slice(&batch.done);
        win.valid.fill(1.0);
        let extractors = (ctx.policy.data[..ctx.nets.actor_start].to_vec(), {
            let c = ctx.nets.critic_start;
            ctx.value.data[..c].to_vec()
        });
        let (mut r1, mut r2) = (Rng::new(4), Rng::new(4));
        let tol = 1e-5;
        let mut worst = 0.0f32;
        for k in 0..3 {
            let m1 = sac.update(&batch, &mut r1);
            let m2 = ctx.update(&win, &mut r2).unwrap();
            let what = format!("{order:?} update {k}: metrics");
            worst = worst.max(close(
                &what,
                &[m1.qf1_loss, m1.qf2_loss, m1.q1_mean, m1.actor_loss],
                &[m2.qf1_loss, m2.qf2_loss, m2.q1_mean, m2.actor_loss],
                tol,
            ));
            worst = worst.max(close(
                &what,
                &[m1.alpha, m1.alpha_loss, m1.entropy],
                &[m2.alpha, m2.alpha_loss, m2.entropy],
                tol,
            ));
        }
        let after = sac.checkpoint();
        for (name, (_, v)) in &after.tensors {
            let (arena, local) = if name.starts_with("actor.") {
                (&ctx.policy, name.clone())
            } else if let Some(rest) = name.strip_prefix("critic") {
                (&ctx.value, format!("q{}", rest.replacen(".q.", ".", 1)))
            } else if let Some(rest) = name.strip_prefix("target") {
                (&ctx.target, format!("q{}", rest.replacen(".q.", ".", 1)))
            } else {
                worst = worst.max(close(name, v, &[ctx.log_alpha], tol));
                continue;
            };
            let e = arena.entry(&local).unwrap();
            worst = worst.max(close(&format!("{order:?} {name}"), v, arena.view(e.slot), tol));
        }
        println!("{order:?}: largest relative difference {worst:e}");
        let c = ctx.nets.critic_start;
        assert!(bits_eq(&ctx.policy.data[..ctx.nets.actor_start], &extractors.0));
        assert!(bits_eq(&ctx.value.data[..c], &extractors.1));
    }
}

// ------------------------------------------------------------ VariBAD-MAPLE's auxiliary task

mod vae_tests {
    use super::*;

    fn tiny_vae() -> ContextSacConfig {
        let v = VaeConfig { decoder_hidden: vec![4], ..VaeConfig::default() };
        ContextSacConfig { vae: Some(v), ..tiny() }
    }

    /// [`tiny_vae`] with the three settings chosen.
    fn tiny_with(
        scaling: VaeScaling,
        input: PolicyInput,
        gradient: VaeGradient,
    ) -> ContextSacConfig {
        let mut c = tiny_vae();
        let v = c.vae.as_mut().unwrap();
        (v.scaling, v.policy_input, v.gradient) = (scaling, input, gradient);
        c
    }

    /// The arrangements the gradient tests go through: the default (official), the one of
    /// configurations written before the settings, VariBAD's input, and the VAE-only extractor
    /// with either input.
    fn arrangements() -> Vec<ContextSacConfig> {
        use {PolicyInput as P, VaeGradient as G, VaeScaling as S};
        vec![
            tiny_vae(),
            tiny_with(S::VariBad, P::Mean, G::Shared),
            tiny_with(S::Official, P::MeanLogvar, G::Shared),
            tiny_with(S::Official, P::Sample, G::VaeOnly),
            tiny_with(S::VariBad, P::Mean, G::VaeOnly),
        ]
    }

    /// The noise of an update, in [`ContextSac::update`]'s order: the SAC draws, both
    /// posterior samples, and (`Sample`) both sides' extra-step draws.
    fn draw_all_noise(ag: &mut ContextSac, b: &SequenceBatch, rng: &mut Rng) {
        draw_noise(ag, b, rng);
        let k = b.rows * b.dims.horizon * ag.cfg.embed_dim;
        let sample = ag.cfg.vae.as_ref().unwrap().policy_input == PolicyInput::Sample;
        let v = ag.vae.as_mut().unwrap();
        rng.fill_normal(&mut v.value.eps[..k]);
        rng.fill_normal(&mut v.policy.eps[..k]);
        if sample {
            let k = b.rows * ag.cfg.embed_dim;
            rng.fill_normal(&mut v.value.eps_extra[..k]);
            rng.fill_normal(&mut v.policy.eps_extra[..k]);
        }
    }

    #[test]
    fn kl_to_the_standard_normal_has_its_closed_form() {
        assert_eq!(vae::kl_to_standard_normal(&[0.0, 0.0], &[0.0, 0.0]), 0.0);
        // ½(μ² + σ² − 1 − 2 log σ) at μ = 0.5, σ = 2: ½(0.25 + 4 − 1 − 2 ln 2).
        let want = 0.5 * (0.25 + 4.0 - 1.0 - 2.0 * 2f64.ln());
        let got = vae::kl_to_standard_normal(&[0.5], &[2f32.ln()]);
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }

    /// The default is the official code's arrangement; a `[settings.vae]` / checkpoint
    /// configuration written before the three settings reads as what it trained with
    /// (VariBAD's scaling, the mean, shared gradients); the names round-trip.
    #[test]
    fn defaults_and_configurations_written_before_the_settings() {
        let d = VaeConfig::default();
        assert_eq!(
            (d.scaling, d.policy_input, d.gradient),
            (VaeScaling::Official, PolicyInput::Sample, VaeGradient::Shared)
        );
        assert_eq!(
            (d.kl_weight, d.loss_weight, d.state_weight, d.reward_weight),
            (0.1, 1.0, 1.0, 1.0)
        );
        // The table as a config.toml / checkpoint of the previous commit wrote it.
        let old = r#"{"decoder_hidden":[256,128],"state_weight":1.0,"reward_weight":1.0,"kl_weight":0.1,"loss_weight":1.0}"#;
        let v: VaeConfig = serde_json::from_str(old).unwrap();
        assert_eq!(
            (v.scaling, v.policy_input, v.gradient),
            (VaeScaling::VariBad, PolicyInput::Mean, VaeGradient::Shared)
        );
        assert_eq!(v.decoder_hidden, vec![256, 128]);
        // A whole agent config of that time builds the agent it trained (the mean's width).
        let mut c = serde_json::to_value(tiny()).unwrap();
        c["vae"] = serde_json::from_str(old).unwrap();
        let c: ContextSacConfig = serde_json::from_value(c).unwrap();
        assert_eq!(c.vae.as_ref().unwrap().policy_input, PolicyInput::Mean);
        assert_eq!(c.context_width(), c.embed_dim);
        let json = serde_json::to_string(&d).unwrap();
        assert!(
            json.contains(r#""scaling":"official""#)
                && json.contains(r#""policy_input":"sample""#)
                && json.contains(r#""gradient":"shared""#),
            "{json}"
        );
        for (text, want) in
            [(r#""varibad""#, VaeScaling::VariBad), (r#""official""#, VaeScaling::Official)]
        {
            assert_eq!(serde_json::from_str::<VaeScaling>(text).unwrap(), want);
        }
        for (text, want) in [
            (r#""sample""#, PolicyInput::Sample),
            (r#""mean""#, PolicyInput::Mean),
            (r#""mean_logvar""#, PolicyInput::MeanLogvar),
        ] {
            assert_eq!(serde_json::from_str::<PolicyInput>(text).unwrap(), want);
        }
        assert_eq!(
            serde_json::from_str::<VaeGradient>(r#""vae_only""#).unwrap(),
            VaeGradient::VaeOnly
        );
        // MeanLogvar doubles what the actor and the critics read.
        let w = tiny_with(VaeScaling::Official, PolicyInput::MeanLogvar, VaeGradient::Shared);
        assert_eq!(w.context_width(), 2 * w.embed_dim);
        let ag = ContextSac::new(w.clone(), &mut Rng::new(0)).unwrap();
        assert_eq!(ag.policy.entry("actor.fc0.weight").unwrap().slot.len, 5 * (2 * 2 + S));
    }

    /// One head with every parameter 0 except the decoder's output bias `b` and the `log σ`
    /// bias `l`: its decoder predicts `b` and its `log σ` is `l` whatever the input.
    fn constant_head(cfg: &VaeConfig, s: usize, b: &[f32], l: f32) -> VaeHead {
        let mut h = VaeHead::new(cfg, (s, 1, 2, 1), 4, 1e-3, &mut Rng::new(0));
        h.arena.data.fill(0.0);
        let last = format!("decoder.fc{}.bias", cfg.decoder_hidden.len());
        let slot = h.arena.entry(&last).unwrap().slot;
        h.arena.view_mut(slot).copy_from_slice(b);
        let slot = h.arena.entry("log_std.fc0.bias").unwrap().slot;
        h.arena.view_mut(slot).fill(l);
        h
    }

    /// The official scaling against a hand computation on two entries, one with a state
    /// change of 30 (clipped to 20, so its target is 1): targets `clip([Δs, r], ±20)/20`, the
    /// squared error summed over the S + 1 dimensions, `+ 0.1·KL`, averaged over the entries;
    /// and its gradient at the decoder's output. VariBAD's scaling on the same entries reads
    /// the raw targets, averaged over the state dimensions.
    #[test]
    fn the_official_scaling_matches_a_hand_computation() {
        let official = VaeConfig { decoder_hidden: vec![2], ..VaeConfig::default() };
        let mut h = constant_head(&official, 2, &[0.5, 0.0, 0.1], 0.5f32.ln());
        let x = VaeInputs {
            h: &[0.3, -0.2, 0.1, 0.4],
            mu: &[0.5, -1.0],
            obs: &[0.0, 1.0, 1.0, -1.0],
            act: &[0.2, -0.7],
            next: &[30.0, 1.5, 0.0, -1.0],
            rew: &[-2.0, 4.0],
            vidx: &[0, 1],
        };
        h.eps[..2].copy_from_slice(&[0.7, -1.3]);
        let l = h.loss_and_backward(&x, None);
        // Entry 0: targets (20/20, 0.5/20, −2/20) = (1, 0.025, −0.1); entry 1: (−0.05, 0, 0.2).
        // State: (0.5 − 1)² + (0 − 0.025)² = 0.250625 and (0.5 + 0.05)² + 0² = 0.3025.
        let state = (0.250625 + 0.3025) / 2.0;
        // Reward: (0.1 + 0.1)² = 0.04 and (0.1 − 0.2)² = 0.01.
        let reward = (0.04 + 0.01) / 2.0;
        // KL at σ = ½: ½(μ² + ¼ − 1 − 2 ln ½) for μ = ½ and μ = −1.
        let kl_of = |m: f64| 0.5 * (m * m + 0.25 - 1.0 - 2.0 * 0.5f64.ln());
        let kl = (kl_of(0.5) + kl_of(-1.0)) / 2.0;
        let total = state + reward + 0.1 * kl;
        for (what, got, want) in [
            ("state", l.state, state),
            ("reward", l.reward, reward),
            ("kl", l.kl, kl),
            ("total", l.total, total),
        ] {
            assert!((got as f64 - want).abs() < 1e-6, "{what}: {got} vs {want}");
        }
        assert!((total - 0.364_627_218).abs() < 1e-8, "{total}");
        // ∂L/∂b_d = Σ_i 2·err_{i,d} / 2: (−0.5 + 0.55), (−0.025 + 0), (0.2 − 0.1); the clipped
        // entry's target is a constant.
        let slot = h.arena.entry("decoder.fc1.bias").unwrap().slot;
        let g = h.arena.grad_of(slot);
        for (got, want) in g.iter().zip([0.05f32, -0.025, 0.1]) {
            assert!((got - want).abs() < 1e-6, "{g:?}");
        }
        // VariBAD's scaling: raw targets, the state error averaged over the 2 dimensions.
        let varibad = VaeConfig { scaling: VaeScaling::VariBad, ..official };
        let mut h = constant_head(&varibad, 2, &[0.5, 0.0, 0.1], 0.5f32.ln());
        let l = h.loss_and_backward(&x, None);
        let state = ((29.5f64.powi(2) + 0.25) / 2.0 + (1.5f64.powi(2) + 0.0) / 2.0) / 2.0;
        let reward = (2.1f64.powi(2) + 3.9f64.powi(2)) / 2.0;
        assert!((l.state as f64 - state).abs() < 1e-3 && (l.reward as f64 - reward).abs() < 1e-4);
    }

    /// The ratio of the two scalings where no clip acts and the decoder predicts 0 (the same
    /// error relative to the target): VariBAD's state term `mean_d Δs²` is `400/S` times the
    /// official `Σ_d (Δs/20)²` (≈ 24 for Walker2d's and HalfCheetah's 17 dimensions, ≈ 36 for
    /// Hopper's 11), its reward term `r²` 400 times `(r/20)²`.
    #[test]
    fn varibads_scaling_is_400_over_s_times_the_official_on_states_and_400_on_rewards() {
        for s in [11usize, 17] {
            let mut rng = Rng::new(s as u64);
            let v = 8;
            let mut draw =
                |k: usize, a: f32| (0..k).map(|_| rng.uniform_range(-a, a)).collect::<Vec<f32>>();
            let (obs, next, rew) = (draw(v * s, 5.0), draw(v * s, 5.0), draw(v, 10.0));
            let (h, mu, act) = (draw(v * 2, 1.0), draw(v, 1.0), draw(v, 1.0));
            let vidx: Vec<usize> = (0..v).collect();
            let x = VaeInputs {
                h: &h,
                mu: &mu,
                obs: &obs,
                act: &act,
                next: &next,
                rew: &rew,
                vidx: &vidx,
            };
            let mut losses = [VaeScaling::Official, VaeScaling::VariBad].map(|scaling| {
                let cfg = VaeConfig { decoder_hidden: vec![3], scaling, ..VaeConfig::default() };
                let mut head = VaeHead::new(&cfg, (s, 1, 2, 1), v, 1e-3, &mut Rng::new(0));
                head.arena.data.fill(0.0);
                head.loss_and_backward(&x, None)
            });
            let [official, varibad] = &mut losses;
            let state_ratio = varibad.state as f64 / official.state as f64;
            let reward_ratio = varibad.reward as f64 / official.reward as f64;
            let want = 400.0 / s as f64;
            assert!((state_ratio / want - 1.0).abs() < 1e-4, "S = {s}: {state_ratio} vs {want}");
            assert!((reward_ratio / 400.0 - 1.0).abs() < 1e-4, "{reward_ratio}");
        }
    }

    /// `fd_passes` on the indices `idx` of the arena `params` picks against `loss` (all of
    /// them when `idx` is empty, none when `None`).
    fn check(
        ag: &mut ContextSac,
        params: fn(&mut ContextSac) -> &mut ParamArena,
        idx: Option<&[usize]>,
        loss: &dyn Fn(&mut ContextSac) -> f64,
        at_least: usize,
        what: &str,
    ) {
        let live = fd_passes(ag, params, idx, loss);
        assert!(live >= at_least, "{what}: {live} clearly non-zero entries");
    }

    /// `½(L1 + L2) + L_vae^v` against finite differences, in the value arena (GRU, embedding,
    /// critics) and in the value extractor's head and decoder, for every arrangement: the
    /// critics' gradient reaches the extractor through the context they read (the sample
    /// `z̃ = μ + σε`, `μ`, or `[μ, 2 log σ]`, so through the `log σ` head too); with `VaeOnly` the
    /// extractor's and the head's gradient is `L_vae^v`'s alone.
    #[test]
    fn critic_and_value_vae_gradients_match_finite_differences() {
        // One seed for all (its draws put no ReLU unit within the difference step of its kink).
        for cfg in arrangements() {
            let mut rng = Rng::new(15);
            let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
            let b = batch(&cfg, &mut rng);
            draw_all_noise(&mut ag, &b, &mut rng);
            ag.forward_extractors(&b);
            ag.compute_target();
            let loss = |ag: &mut ContextSac| {
                ag.forward_extractors(&b);
                let (l1, l2, _) = ag.critic_backward();
                0.5 * (l1 as f64 + l2 as f64) + ag.vae.as_ref().unwrap().last_value.total as f64
            };
            let vae_alone = |ag: &mut ContextSac| {
                ag.forward_extractors(&b);
                ag.critic_backward();
                ag.vae.as_ref().unwrap().last_value.total as f64
            };
            let what = format!("{:?}", cfg.vae);
            let idx = value_indices(&ag);
            if cfg.vae.as_ref().unwrap().gradient == VaeGradient::Shared {
                check(&mut ag, value_arena, Some(&idx), &loss, idx.len() / 2, &what);
                check(&mut ag, value_vae, None, &loss, 10, &what);
            } else {
                let c = ag.nets.critic_start;
                let (ext, crit): (Vec<usize>, Vec<usize>) = idx.iter().partition(|&&i| i < c);
                let w = |p: &str| format!("{p} {what}");
                check(&mut ag, value_arena, Some(&ext), &vae_alone, ext.len() / 2, &w("extractor"));
                check(&mut ag, value_arena, Some(&crit), &loss, crit.len() / 2, &w("critics"));
                check(&mut ag, value_vae, None, &vae_alone, 10, &w("head"));
            }
            assert!(ag.vae.as_ref().unwrap().last_value.total > 0.0);
        }
    }

    /// `L_actor + L_vae^π` against finite differences, in the policy arena and in the policy
    /// extractor's head and decoder, for every arrangement (as the critic side).
    #[test]
    fn actor_and_policy_vae_gradients_match_finite_differences() {
        for cfg in arrangements() {
            let mut rng = Rng::new(16);
            let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
            let b = batch(&cfg, &mut rng);
            draw_all_noise(&mut ag, &b, &mut rng);
            let loss = |ag: &mut ContextSac| {
                ag.forward_extractors(&b);
                ag.policy_sample(false);
                let l = ag.actor_backward() as f64;
                l + ag.vae.as_ref().unwrap().last_policy.total as f64
            };
            let vae_alone = |ag: &mut ContextSac| {
                ag.forward_extractors(&b);
                ag.policy_sample(false);
                ag.actor_backward();
                ag.vae.as_ref().unwrap().last_policy.total as f64
            };
            let what = format!("{:?}", cfg.vae);
            let idx = policy_indices(&ag);
            if cfg.vae.as_ref().unwrap().gradient == VaeGradient::Shared {
                check(&mut ag, policy_arena, Some(&idx), &loss, idx.len() / 2, &what);
                check(&mut ag, policy_vae, None, &loss, 10, &what);
            } else {
                let c = ag.nets.actor_start;
                let (ext, act): (Vec<usize>, Vec<usize>) = idx.iter().partition(|&&i| i < c);
                let w = |p: &str| format!("{p} {what}");
                check(
                    &mut ag,
                    policy_arena,
                    Some(&ext),
                    &vae_alone,
                    ext.len() / 2,
                    &w("extractor"),
                );
                check(&mut ag, policy_arena, Some(&act), &loss, act.len() / 2, &w("actor"));
                check(&mut ag, policy_vae, None, &vae_alone, 10, &w("head"));
            }
        }
    }

    /// What the actor and the critics read, in the update's forward pass: the sample
    /// `μ + σ ⊙ ε` with the entry's draw (the one the decoder decodes), its next-step context
    /// the next column's sample and, at a row's last valid column, the row's extra draw; or
    /// `[μ, 2 log σ]`; the embeddings themselves stay `μ`.
    #[test]
    fn the_contexts_read_are_built_from_the_posterior() {
        for input in [PolicyInput::Sample, PolicyInput::MeanLogvar] {
            let cfg = tiny_with(VaeScaling::Official, input, VaeGradient::Shared);
            let mut rng = Rng::new(21);
            let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
            let b = batch(&cfg, &mut rng);
            draw_all_noise(&mut ag, &b, &mut rng);
            ag.forward_extractors(&b);
            let (e, hd, t) = (cfg.embed_dim, cfg.rnn_hidden, cfg.horizon);
            let sc = &ag.sc;
            let v = sc.vidx.len();
            assert_eq!(v, 3); // row 0: both columns; row 1: its first
            let mu = ag.policy_context(&sc.yc_p[..v * hd], v);
            let mun = ag.policy_context(&sc.win.hnc_p[..v * hd], v);
            assert_eq!(mu, sc.mu_p[..v * e]);
            let head = &ag.vae.as_ref().unwrap().policy;
            let mut cache = head.log_std_cache(v);
            let ls = head.log_std_forward(&sc.yc_p[..v * hd], v, &mut cache).to_vec();
            let lsn = head.log_std_forward(&sc.win.hnc_p[..v * hd], v, &mut cache).to_vec();
            for i in 0..v {
                let o = sc.vidx[i];
                let (r, k) = (o / t, o % t);
                let next_eps = if k + 1 < sc.lens[r] {
                    &head.eps[(o + 1) * e..(o + 2) * e]
                } else {
                    &head.eps_extra[r * e..(r + 1) * e]
                };
                for j in 0..e {
                    let (now, next) = match input {
                        PolicyInput::Sample => (
                            vec![mu[i * e + j] + ls[i * e + j].exp() * head.eps[o * e + j]],
                            vec![mun[i * e + j] + lsn[i * e + j].exp() * next_eps[j]],
                        ),
                        _ => (
                            vec![mu[i * e + j], 2.0 * ls[i * e + j]],
                            vec![mun[i * e + j], 2.0 * lsn[i * e + j]],
                        ),
                    };
                    let f = now.len();
                    for (q, (&w, &wn)) in now.iter().zip(&next).enumerate() {
                        let at = i * f * e + q * e + j;
                        assert_eq!(sc.zp[at], w, "{input:?} entry {i} unit {j}");
                        assert_eq!(sc.zpn[at], wn, "{input:?} next entry {i} unit {j}");
                    }
                }
            }
            // Inside row 0's prefix the next-step context is the next column's.
            let w = e * cfg.vae.as_ref().unwrap().context_factor();
            assert_eq!(sc.zpn[..w], sc.zp[w..2 * w]);
            assert!(sc.zv[..v * w].iter().zip(&sc.mu_v).any(|(a, b)| a != b));
        }
    }

    /// At weight 0 the auxiliary task changes nothing of MAPLE's update (same noise given),
    /// with either scaling, when the policy reads the mean and the gradients are shared.
    #[test]
    fn at_weight_zero_the_update_is_maples() {
        for scaling in [VaeScaling::Official, VaeScaling::VariBad] {
            let off = tiny();
            let mut v = tiny_with(scaling, PolicyInput::Mean, VaeGradient::Shared).vae.unwrap();
            v.loss_weight = 0.0;
            let on = ContextSacConfig { vae: Some(v), ..tiny() };
            let mut a = ContextSac::new(off.clone(), &mut Rng::new(3)).unwrap();
            let mut b = ContextSac::new(on, &mut Rng::new(3)).unwrap();
            assert_eq!(a.policy.data, b.policy.data);
            let mut rng = Rng::new(4);
            for _ in 0..4 {
                let batch = batch(&off, &mut rng);
                draw_all_noise(&mut b, &batch, &mut rng.clone());
                draw_noise(&mut a, &batch, &mut rng);
                let (ma, mb) = (a.update_with_noise(&batch), b.update_with_noise(&batch));
                assert_eq!(ma.actor_loss, mb.actor_loss);
                assert_eq!((ma.qf1_loss, ma.qf2_loss), (mb.qf1_loss, mb.qf2_loss));
                assert!(mb.vae.is_some_and(|v| v.total == 0.0 && v.state > 0.0));
            }
            assert_eq!(a.policy.data, b.policy.data, "{scaling:?}");
            assert_eq!(a.value.data, b.value.data, "{scaling:?}");
            assert_eq!(a.target.data, b.target.data, "{scaling:?}");
        }
    }

    /// Acting under each input: deterministic acting reads `μ` (`Sample`, `Mean`: the same
    /// actions bit for bit) or `[μ, 2 log σ]`; sampled acting under `Sample` reads
    /// `μ + σ ε` with `n·E` draws after the action's; the contexts read out stay `μ`.
    #[test]
    fn acting_reads_the_configured_context() {
        let n = 5;
        let build = |input| {
            let cfg = tiny_with(VaeScaling::Official, input, VaeGradient::Shared);
            ContextSac::new(cfg, &mut Rng::new(30)).unwrap()
        };
        let [sample, mean, logvar] =
            [PolicyInput::Sample, PolicyInput::Mean, PolicyInput::MeanLogvar].map(build);
        let (e, hd) = (sample.cfg.embed_dim, sample.cfg.rnn_hidden);
        let mut rng = Rng::new(31);
        let mut draw = |k: usize| (0..k).map(|_| rng.normal()).collect::<Vec<f32>>();
        let (obs, last, hid) = (draw(n * S), draw(n * A), draw(n * hd));
        let act = |ag: &ContextSac, det: bool, noise: &mut Rng| {
            let mut sc = ag.act_scratch(n);
            let (mut a, mut h) = (vec![0.0; n * A], vec![0.0; n * hd]);
            ag.act_into(&obs, &last, &vec![0.0; n], &hid, n, det, noise, &mut sc, &mut a, &mut h);
            (a, h, sc.contexts()[..n * e].to_vec())
        };
        let det = act(&sample, true, &mut Rng::new(1));
        assert_eq!(det, act(&mean, true, &mut Rng::new(1)));
        // The actor on a given context, by hand.
        let by_hand = |ag: &ContextSac, ctx: &[f32], eps: Option<&[f32]>| {
            let w = ctx.len() / n;
            let x: Vec<f32> = (0..n)
                .flat_map(|i| {
                    ctx[i * w..(i + 1) * w]
                        .iter()
                        .chain(&obs[i * S..(i + 1) * S])
                        .copied()
                        .collect::<Vec<_>>()
                })
                .collect();
            let mut cache = ag.nets.actor.cache(n);
            let out = ag.nets.actor.forward(&ag.policy.data, &x, n, &mut cache).to_vec();
            let (mut m, mut l) = (vec![0.0; n * A], vec![0.0; n * A]);
            split_halves(&out, A, n, &mut m, &mut l);
            let mut a = vec![0.0; n * A];
            match eps {
                None => ag.head.deterministic(&m, &mut a),
                Some(eps) => {
                    let (mut lp, mut hc) = (vec![0.0; n], GaussianCache::new(n, A));
                    ag.head.sample(&m, &l, eps, n, &mut a, &mut lp, &mut hc);
                }
            }
            a
        };
        let near = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(u, v)| (u - v).abs() < 1e-5);
        let head_ls = |ag: &ContextSac, h: &[f32]| {
            let head = &ag.vae.as_ref().unwrap().policy;
            head.log_std_forward(h, n, &mut head.log_std_cache(n)).to_vec()
        };
        // Sampled, under `Sample`: the action's draws, then the context's.
        let mut noise = Rng::new(2);
        let (a, h, z) = act(&sample, false, &mut noise.clone());
        let eps_a: Vec<f32> = (0..n * A).map(|_| noise.normal()).collect();
        let eps_z: Vec<f32> = (0..n * e).map(|_| noise.normal()).collect();
        let mu = sample.policy_context(&h, n);
        assert!(near(&z, &mu));
        let ls = head_ls(&sample, &h);
        let zt: Vec<f32> = (0..n * e).map(|j| mu[j] + ls[j].exp() * eps_z[j]).collect();
        assert!(near(&a, &by_hand(&sample, &zt, Some(&eps_a))), "{a:?}");
        assert!(!near(&a, &by_hand(&sample, &mu, Some(&eps_a))));
        // `MeanLogvar`, deterministic: [μ, 2 log σ].
        let (a, h, z) = act(&logvar, true, &mut Rng::new(1));
        let mu = logvar.policy_context(&h, n);
        let ls = head_ls(&logvar, &h);
        let ctx: Vec<f32> = (0..n)
            .flat_map(|i| {
                let m = mu[i * e..(i + 1) * e].iter().copied();
                m.chain(ls[i * e..(i + 1) * e].iter().map(|l| 2.0 * l)).collect::<Vec<_>>()
            })
            .collect();
        assert!(near(&z, &mu));
        assert!(near(&a, &by_hand(&logvar, &ctx, None)), "{a:?}");
        // Its exported step carries the `log σ` head: E·Hd + E more parameters than the mean's
        // and an actor twice as wide on the context.
        let (gm, gl) = (mean.onnx_policy_step(), logvar.onnx_policy_step());
        let actor_extra = 5 * e; // the actor's first layer reads E more inputs (5 units)
        assert_eq!(gl.parameter_count(), gm.parameter_count() + e * hd + e + actor_extra + 1);
    }

    /// Acting on more rows than a block, under `Sample` (sampled contexts split with the rows)
    /// and `MeanLogvar`, gives the same actions whatever the thread count.
    #[test]
    fn acting_on_posterior_contexts_does_not_depend_on_threads() {
        for input in [PolicyInput::Sample, PolicyInput::MeanLogvar] {
            let cfg = tiny_with(VaeScaling::Official, input, VaeGradient::Shared);
            let mut rng = Rng::new(9);
            let ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
            let (n, hd) = (2 * ACT_BLOCK_ROWS + 88, cfg.rnn_hidden);
            let mut draw = |len: usize| (0..len).map(|_| rng.normal()).collect::<Vec<f32>>();
            let (obs, last, h) = (draw(n * S), draw(n * A), draw(n * hd));
            let act_on = |threads: usize, deterministic: bool| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| {
                    let mut sc = ag.act_scratch(n);
                    let (mut a, mut hn) = (vec![0.0; n * A], vec![0.0; n * hd]);
                    let mut noise = Rng::new(3);
                    ag.act_into(
                        &obs,
                        &last,
                        &vec![0.0; n],
                        &h,
                        n,
                        deterministic,
                        &mut noise,
                        &mut sc,
                        &mut a,
                        &mut hn,
                    );
                    (a, hn, sc.log_probs()[..n].to_vec(), noise.normal())
                })
            };
            for deterministic in [false, true] {
                let one = act_on(1, deterministic);
                assert_eq!(
                    one,
                    act_on(2, deterministic),
                    "{input:?} deterministic = {deterministic}"
                );
                assert_eq!(
                    one,
                    act_on(3, deterministic),
                    "{input:?} deterministic = {deterministic}"
                );
            }
        }
    }

    /// The heads, decoders and their optimisers survive save/load and save_state/load_state;
    /// a resumed agent continues bitwise.
    #[test]
    fn checkpoints_and_states_keep_the_auxiliary_task() {
        let cfg = ContextSacConfig { freeze_policy_extractor: true, ..tiny_vae() };
        let mut rng = Rng::new(9);
        let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
        let policy_before = ag.policy.data.clone();
        let vae_before = ag.vae.as_ref().unwrap().policy.arena.data.clone();
        for _ in 0..3 {
            let b = batch(&cfg, &mut rng);
            ag.update(&b, &mut rng).unwrap();
        }
        // Frozen: the policy extractor keeps its values, its decoder still learns.
        let k = ag.nets.actor_start;
        assert_eq!(ag.policy.data[..k], policy_before[..k]);
        assert_ne!(ag.vae.as_ref().unwrap().policy.arena.data, vae_before);
        let dir = std::env::temp_dir().join(format!("maple-vae-sac-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        ag.save(&dir.join("agent.safetensors")).unwrap();
        let back = ContextSac::load(&dir.join("agent.safetensors")).unwrap();
        assert_eq!(back.config(), &cfg);
        let (v0, v1) = (ag.vae.as_ref().unwrap(), back.vae.as_ref().unwrap());
        assert_eq!(v0.value.arena.data, v1.value.arena.data);
        assert_eq!(v0.policy.arena.data, v1.policy.arena.data);
        ag.save_state(&dir.join("state.safetensors")).unwrap();
        let mut resumed = ContextSac::load_state(&dir.join("state.safetensors")).unwrap();
        let b = batch(&cfg, &mut rng);
        let m0 = ag.update(&b, &mut rng.clone()).unwrap();
        let m1 = resumed.update(&b, &mut rng).unwrap();
        assert_eq!(m0.vae, m1.vae);
        assert_eq!(ag.value.data, resumed.value.data);
        assert_eq!(
            ag.vae.as_ref().unwrap().value.arena.data,
            resumed.vae.as_ref().unwrap().value.arena.data
        );
        std::fs::remove_dir_all(&dir).ok();
        let bad = ContextSacConfig { context: false, ..tiny_vae() };
        assert!(matches!(
            ContextSac::new(bad, &mut Rng::new(0)),
            Err(ContextSacError::Config { field: "vae", .. })
        ));
        let neg = VaeConfig { kl_weight: -1.0, ..VaeConfig::default() };
        assert!(matches!(
            ContextSac::new(ContextSacConfig { vae: Some(neg), ..tiny() }, &mut Rng::new(0)),
            Err(ContextSacError::Config { field: "vae.kl_weight", .. })
        ));
    }

    /// A probe where only the reconstruction can identify the dynamics: `s_{t+1} = s_t + 2c·a_t`
    /// with `c ∈ {−1, +1}` per window, every reward 0 (the RL losses carry no information
    /// about `c`). With the auxiliary task the decoder's state error falls well below what any
    /// predictor blind to `c` can reach (`E[(2a)²] = 4/3` per step), so the contexts carry
    /// `c`; and the value context separates the two dynamics far better than MAPLE's after the
    /// same updates.
    #[test]
    fn only_the_reconstruction_identifies_the_dynamics() {
        let (t, rows) = (4usize, 64usize);
        let mut base = ContextSacConfig::new(1, 1);
        base.rnn_hidden = 16;
        base.embed_dim = 4;
        base.actor_hidden = vec![16];
        base.critic_hidden = vec![16];
        base.batch_rows = rows;
        base.horizon = t;
        (base.actor_lr, base.critic_lr, base.alpha_lr) = (3e-3, 3e-3, 3e-3);
        // VariBAD's scaling and the mean (the numbers of docs/ALGORITHM.md were measured so).
        let vae = VaeConfig {
            decoder_hidden: vec![32, 32],
            scaling: VaeScaling::VariBad,
            policy_input: PolicyInput::Mean,
            ..VaeConfig::default()
        };
        let fill = |b: &mut SequenceBatch, rng: &mut Rng, cs: &mut Vec<f32>| {
            cs.clear();
            b.valid.fill(1.0);
            for r in 0..rows {
                let c = if rng.below(2) == 0 { -1.0 } else { 1.0 };
                cs.push(c);
                let mut s = rng.uniform_range(-1.0, 1.0);
                let mut last = 0.0;
                for k in 0..t {
                    let o = r * t + k;
                    let a = rng.uniform_range(-1.0, 1.0);
                    b.observations[o] = s;
                    b.last_actions[o] = last;
                    b.actions[o] = a;
                    s += 2.0 * c * a;
                    b.next_observations[o] = s;
                    b.rewards[o] = 0.0;
                    b.terminals[o] = 0.0;
                    last = a;
                }
            }
        };
        // Fisher separation of the value context at the last column: ‖m₊ − m₋‖² over the
        // pooled within-class variance.
        let separation = |ag: &mut ContextSac, rng: &mut Rng| {
            let mut b = SequenceBatch::new(dims(&ag.cfg), rows);
            let mut cs = Vec::new();
            fill(&mut b, rng, &mut cs);
            ag.forward_extractors(&b);
            let e = ag.cfg.embed_dim;
            let (mut m, mut n) = ([vec![0.0f64; e], vec![0.0f64; e]], [0.0f64; 2]);
            // The posterior mean (what the critics read under `Mean`).
            let mu = if ag.sc.post { &ag.sc.mu_v } else { &ag.sc.zv };
            let z = |r: usize| &mu[(r * t + t - 1) * e..(r * t + t) * e];
            for r in 0..rows {
                let j = usize::from(cs[r] > 0.0);
                n[j] += 1.0;
                m[j].iter_mut().zip(z(r)).for_each(|(m, &v)| *m += v as f64);
            }
            for j in 0..2 {
                m[j].iter_mut().for_each(|v| *v /= n[j]);
            }
            let mut within = 0.0;
            for r in 0..rows {
                let j = usize::from(cs[r] > 0.0);
                within += z(r).iter().zip(&m[j]).map(|(&v, m)| (v as f64 - m).powi(2)).sum::<f64>();
            }
            let between: f64 = m[0].iter().zip(&m[1]).map(|(a, b)| (a - b).powi(2)).sum();
            between / (within / rows as f64).max(1e-12)
        };
        let train = |cfg: ContextSacConfig| {
            let mut rng = Rng::new(1);
            let mut ag = ContextSac::new(cfg.clone(), &mut rng).unwrap();
            let mut b = SequenceBatch::new(dims(&cfg), rows);
            let mut cs = Vec::new();
            let mut last = None;
            for _ in 0..600 {
                fill(&mut b, &mut rng, &mut cs);
                last = ag.update(&b, &mut rng).unwrap().vae;
            }
            let sep = separation(&mut ag, &mut Rng::new(99));
            (last, sep)
        };
        let (vae_losses, sep_vae) = train(ContextSacConfig { vae: Some(vae), ..base.clone() });
        let (_, sep_maple) = train(base);
        let blind = 4.0 / 3.0;
        let state = vae_losses.unwrap().state;
        // Step 0 has seen no transition (a quarter of the entries): its floor is blind/4.
        assert!(state < 0.6 * blind, "state reconstruction {state} vs blind {blind}");
        assert!(sep_vae > 1.0 && sep_vae > 5.0 * sep_maple, "separation {sep_vae} vs {sep_maple}");
    }
}
