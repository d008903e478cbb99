"""One iteration's advantages and value targets against NumPy, written from the definitions: the
value net's forward pass, the bootstrap value of each step (V(s_t+1) within an episode, 0 at a
terminal step, V(final obs) at a bootstrapped truncation, V(last obs) after the last row of a
truncate_episodes batch), A_t = sum_l (gamma lam)^l delta_t+l over the rest of the episode,
targets A + V, and the advantages standardised over the steps the loss sees. On a fake env whose
episodes end at the goal, in a collision and at the time limit; both batch modes, truncations
bootstrapped and terminal; two iterations, so complete_episodes carries an episode over."""

import jax
import numpy as np

from tests.ppo.conftest import TRUNC_EVERY, TRUNC_L

VALUE_GAIN = 100.0  # value outputs O(1) instead of RLlib's O(0.01), so a miswiring shows


def value_layers(params):
    """Names of the value MLP's layers in order (flax's Dense_<i>)."""
    return sorted(params["value"], key=lambda name: int(name.rsplit("_", 1)[1]))


def louder_values(params):
    """`params` with the value net's output layer scaled by VALUE_GAIN."""
    value = dict(params["value"])
    last = value_layers(params)[-1]
    value[last] = {**value[last], "kernel": value[last]["kernel"] * VALUE_GAIN}
    return {**params, "value": value}


def np_value(params, x):
    """The value MLP (tanh hidden layers, linear output) in NumPy, x (..., D) -> (...)."""
    layers = value_layers(params)
    h = np.asarray(x, np.float64)
    for i, name in enumerate(layers):
        w, b = (np.asarray(params["value"][name][k], np.float64) for k in ("kernel", "bias"))
        h = h @ w + b
        if i < len(layers) - 1:
            h = np.tanh(h)
    return h[..., 0]


def np_flat(obs, distance_scale_m):
    """Flat observations (N, D) of the fake env's obs dict (N, ...): depth, heading, distance."""
    depth = np.asarray(obs["depth"])
    n = depth.shape[0]
    heading = np.asarray(obs["heading"]).reshape(n, 1)
    distance = np.asarray(obs["distance"]).reshape(n, 1) / distance_scale_m
    return np.concatenate([depth.reshape(n, -1), heading, distance], axis=1)


def reference(reward, value, next_value, done, mask, gamma, lam):
    """GAE by its definition: A_t = sum_{l >= 0} (gamma lam)^l delta_{t+l} up to the episode's
    last step in the buffer, delta_k = r_k + gamma next_k - V_k; targets A + V; advantages
    standardised over `mask` ((x - mean) / max(std, 1e-4), RLlib's), 0 elsewhere."""
    rows, envs = reward.shape
    delta = reward + gamma * next_value - value
    adv = np.zeros((rows, envs))
    for n in range(envs):
        for t in range(rows):
            k = t
            while True:
                adv[t, n] += (gamma * lam) ** (k - t) * delta[k, n]
                if done[k, n] or k == rows - 1:
                    break
                k += 1
    targets = adv + value
    a = adv[mask]
    std_adv = np.where(mask, (adv - a.mean()) / max(a.std(), 1e-4), 0.0)
    return std_adv, targets


def check_iteration(fake, ts, sampled_with, it):
    """Runs one probed iteration from `ts` and checks its SGD data against `reference`.
    `sampled_with[r]` are the params row r of the buffer was sampled with. Returns the next
    state and the rollout."""
    cfg, trainer = fake.config, fake.trainer
    ppo = cfg.ppo
    new, metrics, data, r = jax.device_get(fake.probe(ts))
    rows, n = trainer.buffer_rows, cfg.num_envs
    buf = r.buffer
    obs = np.asarray(buf.obs, np.float64)
    mask = np.asarray(r.mask)
    done = np.asarray(buf.done) > 0
    # rows that hold steps: carried ones, then the new rows filled (complete_episodes pads)
    filled = np.arange(rows - trainer.carry_rows) < int(r.env_steps) // n
    present = np.concatenate([np.asarray(ts.carry_present), np.repeat(filled[:, None], n, 1)])
    assert not np.any(mask & ~present)
    # the re-drawn rollout is the one the iteration trained on
    np.testing.assert_array_equal(np.asarray(data.obs).reshape(obs.shape), buf.obs)
    np.testing.assert_array_equal(np.asarray(data.value_old).reshape(rows, n), buf.value)

    # which steps were truncated, from the episode index the fake encodes in the observation
    episode, step = np.rint(obs[..., 0]).astype(int), np.rint(obs[..., 1]).astype(int)
    truncated = done & (episode % TRUNC_EVERY == TRUNC_EVERY - 1)
    assert np.all(step[truncated] == TRUNC_L - 1)
    np.testing.assert_array_equal(np.asarray(buf.timeout) > 0, truncated)
    # the batch has episodes that end in each way
    for outcome in (buf.goal, buf.collision, buf.timeout):
        assert np.any((np.asarray(outcome) > 0) & mask)

    # values as sampled, and the bootstrap values, from NumPy's value net
    value = np.stack([np_value(sampled_with[i], obs[i]) for i in range(rows)]) * present
    np.testing.assert_allclose(buf.value, value, rtol=1e-4, atol=1e-5)
    final_obs = obs.copy()
    final_obs[..., 1] += 1  # the fake's terminal observation: one step further
    trunc_value = np.stack([np_value(sampled_with[i], final_obs[i]) for i in range(rows)])
    boot = np.where(truncated & present & cfg.bootstrap_truncated, trunc_value, 0.0)
    np.testing.assert_allclose(buf.trunc_value, boot, rtol=1e-4, atol=1e-5)
    if cfg.batch_mode == "truncate_episodes":
        last = np_value(ts.params, np_flat(r.env_state.obs, ppo.distance_scale_m))
        assert np.all(mask) and np.any(~done[-1])  # some tails bootstrap from the last value
    else:
        last = np.zeros(n)  # never used: a step the loss sees is followed by its episode's end
        assert not np.any(mask & ~np.flip(np.cumsum(np.flip(done, 0), 0), 0).astype(bool))
    next_value = np.where(done, boot, np.concatenate([value[1:], last[None]]))

    reward = np.asarray(buf.reward, np.float64) * ppo.reward_scale
    adv, targets = reference(reward, value, next_value, done, mask, ppo.gamma, ppo.gae_lambda)
    got_adv = np.asarray(data.advantage).reshape(rows, n)
    got_targets = np.asarray(data.value_target).reshape(rows, n)
    np.testing.assert_allclose(got_adv, adv, rtol=1e-4, atol=1e-4, err_msg=f"iteration {it}")
    np.testing.assert_allclose(
        got_targets[mask], targets[mask], rtol=1e-4, atol=1e-5, err_msg=f"iteration {it}"
    )
    assert int(metrics["batch_steps"]) == mask.sum()
    return new, r


def test_advantages_and_targets_match_numpy(truncating_probe):
    fake = truncating_probe
    trainer = fake.trainer
    rows, carry_rows = trainer.buffer_rows, trainer.carry_rows
    ts = fake.init(jax.random.PRNGKey(0))
    ts = ts.replace(params=louder_values(ts.params))
    first = jax.device_get(ts.params)
    new, _ = check_iteration(fake, ts, [first] * rows, 1)
    second = jax.device_get(new.params)
    last = value_layers(first)[-1]
    # SGD moved the value net, so carried rows (sampled with `first`) tell the params apart
    assert not np.allclose(first["value"][last]["kernel"], second["value"][last]["kernel"])
    _, r = check_iteration(fake, new, [first] * carry_rows + [second] * (rows - carry_rows), 2)
    if carry_rows:
        assert np.any(np.asarray(r.mask)[:carry_rows])  # an episode carried into the batch
