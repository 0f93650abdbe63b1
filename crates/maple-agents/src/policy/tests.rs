use super::*;

/// Acting step by step gives the same distributions and values as the sequence forward.
#[test]
fn act_matches_forward_seq() {
    for arch in [Arch::Mlp, Arch::Gru { hidden: 5 }] {
        let cfg = ActorCriticConfig {
            arch,
            hidden: vec![7],
            actor_head_scale: 1.0,
            ..ActorCriticConfig::new(3, 2)
        };
        let mut rng = Rng::new(4);
        let ac = ActorCritic::new(cfg, &mut rng).unwrap();
        let (b, t) = (2, 4);
        let mut obs = vec![0.0; b * t * 3];
        rng.fill_normal(&mut obs);
        let mut ws = ac.seq_workspace(b, t);
        ac.forward_seq(&obs, None, b, t, &mut ws);
        let mut st = ac.initial_state(b);
        let mut sc = ac.act_scratch(b);
        for s in 0..t {
            let x: Vec<f32> =
                (0..b).flat_map(|i| obs[(i * t + s) * 3..(i * t + s + 1) * 3].to_vec()).collect();
            ac.act(&x, b, &mut st, &mut sc);
            for i in 0..b {
                let r = i * t + s;
                assert!((sc.values()[i] - ws.values()[r]).abs() < 1e-5);
                for a in 0..2 {
                    assert!((sc.head.log_prob(i, a) - ws.head.log_prob(r, a)).abs() < 1e-5);
                }
            }
        }
    }
}

/// The analytic gradient of a scalar mix of log-prob, entropy and value matches central
/// finite differences through the GRU and both MLPs.
#[test]
fn backward_seq_matches_finite_differences() {
    let cfg = ActorCriticConfig {
        arch: Arch::Gru { hidden: 3 },
        hidden: vec![4],
        actor_head_scale: 1.0,
        ..ActorCriticConfig::new(2, 2)
    };
    let mut rng = Rng::new(9);
    let mut ac = ActorCritic::new(cfg, &mut rng).unwrap();
    let (b, t) = (2, 3);
    let mut obs = vec![0.0; b * t * 2];
    rng.fill_normal(&mut obs);
    let actions = [0, 1, 1, 0, 1, 0];
    let (wl, we, wv) =
        ([0.3f32, -0.2, 0.5, 0.1, -0.4, 0.2], 0.7f32, [0.2f32, 0.1, -0.3, 0.4, 0.5, -0.1]);
    let mut ws = ac.seq_workspace(b, t);
    let loss = |ac: &ActorCritic, ws: &mut SeqWorkspace| -> f64 {
        ac.forward_seq(&obs, None, b, t, ws);
        (0..b * t)
            .map(|r| {
                (wl[r] * ws.head.log_prob(r, actions[r])
                    + we * ws.head.entropy(r)
                    + wv[r] * ws.values()[r]) as f64
            })
            .sum()
    };
    loss(&ac, &mut ws);
    ac.arena.zero_grad();
    ac.backward_seq(&obs, &actions, &wl, &[we; 6], &wv, &mut ws);
    let grad = ac.arena.grad.clone();
    let eps = 1e-2f32;
    for i in (0..ac.arena.len()).step_by(3) {
        let x0 = ac.arena.data[i];
        ac.arena.data[i] = x0 + eps;
        let lp = loss(&ac, &mut ws);
        ac.arena.data[i] = x0 - eps;
        let lm = loss(&ac, &mut ws);
        ac.arena.data[i] = x0;
        let fd = (lp - lm) / (2.0 * eps as f64);
        assert!(
            (fd - grad[i] as f64).abs() < 2e-3 + 2e-2 * fd.abs(),
            "param {i}: fd {fd} vs {}",
            grad[i]
        );
    }
}
