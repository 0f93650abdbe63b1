"""`Policy`: determinism (two loads act alike; sampling repeats for a seed), the recurrent
state kept per environment, and the stateless SAC baselines."""

import numpy as np

import maple_rs


def observations(steps, n, seed=0):
    return np.random.default_rng(seed).normal(size=(steps, n, 11)).astype(np.float32)


def rollout(policy, obs, **kw):
    return np.stack([policy.act(o, **kw) for o in obs])


def test_two_loads_of_a_run_act_identically(maple_run):
    obs = observations(30, 3)
    a = rollout(maple_rs.load_policy(str(maple_run), n=3), obs)
    b = rollout(maple_rs.load_policy(str(maple_run), n=3), obs)
    assert a.dtype == np.float32 and a.shape == (30, 3, 3)
    assert np.array_equal(a, b)
    assert np.all(np.abs(a) <= 1.0)


def test_sampled_acting_repeats_for_a_seed(maple_run):
    obs = observations(20, 2)
    p = maple_rs.load_policy(str(maple_run), n=2, seed=7)
    first = rollout(p, obs, deterministic=False)
    p.reset(seed=7)
    again = rollout(p, obs, deterministic=False)
    assert np.array_equal(first, again)
    other = maple_rs.load_policy(str(maple_run), n=2, seed=7)
    assert np.array_equal(rollout(other, obs, deterministic=False), first)
    p.reset(seed=8)
    assert not np.array_equal(rollout(p, obs, deterministic=False), first)
    # `act(seed=...)` restarts the stream for that call.
    p.reset()
    x = p.act(obs[0], deterministic=False, seed=3)
    p.reset()
    assert np.array_equal(p.act(obs[0], deterministic=False, seed=3), x)
    # Sampled actions differ from the deterministic ones, and without a seed the stream goes on.
    p.reset()
    assert not np.array_equal(x, p.act(obs[0]))
    p.reset()
    assert not np.array_equal(p.act(obs[0], deterministic=False),
                              p.act(obs[0], deterministic=False))


def test_the_recurrent_state_is_kept_per_environment(maple_run):
    p = maple_rs.load_policy(str(maple_run), n=2)
    assert p.hidden_state.shape == (2, p.hidden_dim) and not p.hidden_state.any()
    assert p.context.shape == (2, p.context_dim) and p.hidden_dim == 8
    x = np.ones((2, 11), np.float32)
    a0 = p.act(x)
    assert p.hidden_state.any() and p.context.any()
    assert np.array_equal(p.last_action, a0)
    a1 = p.act(x)
    assert not np.array_equal(a0, a1), "the same observation gives another action later"
    # Resetting environment 1 only: it acts as at the start, environment 0 goes on.
    p.reset_at([1])
    assert not p.hidden_state[1].any() and p.hidden_state[0].any()
    a2 = p.act(x)
    assert np.array_equal(a2[1], a0[1])
    assert not np.array_equal(a2[0], a0[0])
    # A float64 observation is rounded to float32 first.
    q = maple_rs.load_policy(str(maple_run), n=2)
    assert np.array_equal(q.act(x.astype(np.float64) + 1e-12), a0)
    # The state arrays are copies.
    h = p.hidden_state
    h[:] = 5
    assert not np.array_equal(p.hidden_state, h)
    # reset(n) changes the number of environments.
    p.reset(4)
    assert p.n_envs == 4 and p.act(np.ones((4, 11), np.float32)).shape == (4, 3)


def test_sac_baselines_are_stateless(sac_run):
    p = maple_rs.load_policy(str(sac_run))
    assert (p.algo, p.hidden_dim, p.context_dim) == ("sac-offline", 0, 0)
    x = observations(1, 5)[0]
    a = p.act(x)  # any number of rows
    assert a.shape == (5, 3)
    assert np.array_equal(p.act(x), a)
    assert p.hidden_state.shape == (5, 0) and p.context.shape == (5, 0)
    assert np.array_equal(p.act(x[2:3]), a[2:3])
    assert p.updates == 10
    r = repr(p)
    assert "sac-offline" in r and "hopper" in r
