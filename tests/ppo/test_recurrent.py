"""The recurrent learner (`PPOConfig.memory` gru) on the truncating fake env, against plain Python
references: the rollout replayed step by step (the hidden state carried, reset after dones, a
truncation bootstrapped with its own step's hidden state), the loss of a minibatch recomputed
with a Python loop over t calling the cell one step at a time, the learner's first minibatch
recomputing the rollout's log-probs and values, the GRU's reset at a done, and the config's
checks. One compiled trainer serves every test."""

import dataclasses
import functools
import re
from types import SimpleNamespace

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl.ppo import config as C
from uav_rl.ppo import learning, losses
from uav_rl.ppo import networks as nets
from uav_rl.ppo import train as T

from .conftest import fast_fake_config, truncating_fake_env

GRU = 8  # hidden units
N, ROLL = 4, 12  # envs, rollout length (fast_fake_config's 48-step batch)
SEQS = 2  # sequences per minibatch: 24 steps
LOSS_ARGS = {"clip_param": 0.3, "vf_clip_param": 0.5, "vf_loss_coeff": 0.7, "entropy_coeff": 0.01}


def gru_config(**ppo) -> C.TrainConfig:
    base = fast_fake_config()
    fields = {"memory": "gru", "gru_size": GRU, "minibatch_size": SEQS * ROLL, **ppo}
    return base.replace(ppo=dataclasses.replace(base.ppo, **fields))


@pytest.fixture(scope="module")
def gru():
    """The trainer, its first state, the first iteration's rollout and the SGD data that
    iteration builds (`losses.SequenceMinibatch` [N, T], caught while it is traced), and the
    state after it; `unroll` jitted, for every test's [T, 2] sequences."""
    config = gru_config()
    trainer = T.make_trainer(config, truncating_fake_env())
    ts = jax.jit(trainer.init)(jax.random.PRNGKey(3))
    seen = []
    real = losses.SequenceMinibatch

    def spy(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return seen[-1]

    def probe(ts):
        with pytest.MonkeyPatch.context() as mp:  # active while traced, the only time it runs
            mp.setattr(losses, "SequenceMinibatch", spy)
            new, _ = trainer.iteration(ts)
        return new, seen[-1], trainer.rollout(ts, T.rollout_key(ts))

    ts1, data, ro = jax.jit(probe)(ts)
    unroll = jax.jit(trainer.networks.unroll)
    return SimpleNamespace(
        config=config, trainer=trainer, ts=ts, ro=ro, data=data, later=ts1, unroll=unroll
    )


def test_rollout_replayed_step_by_step(gru):
    """A Python loop over the rollout's steps, one `networks.step` and one env step at a time
    with the rollout's keys, gives its logits, values, actions and truncation values; the
    hidden state it ends with and the tail's value are the rollout's."""
    trainer, ts, ro = gru.trainer, gru.ts, gru.ro
    networks, env, scale = trainer.networks, trainer.env, gru.config.ppo.distance_scale_m
    buf = ro.buffer
    done, truncated = np.asarray(buf.done) > 0, np.asarray(buf.trunc_value) != 0
    assert done.sum() > truncated.sum() > 0  # episodes that end and truncations among them

    @jax.jit
    def one_step(state, hidden, key):
        x = nets.flatten_obs(state.obs, scale)
        hidden, logits, value = networks.step(ts.params, hidden, x)
        action = nets.sample_action(key, logits)
        state = jax.vmap(env.step)(state, action)
        final = nets.flatten_obs(state.info["final_obs"], scale)
        trunc = networks.value_step(ts.params, hidden["value"], final)[1] * state.info["truncated"]
        keep = 1.0 - state.done[:, None]
        return state, {k: h * keep for k, h in hidden.items()}, (action, logits, value, trunc)

    state, hidden = ts.env_state, ts.hidden
    for t, key in enumerate(jax.random.split(T.rollout_key(ts), ROLL)):
        state, hidden, (action, logits, value, trunc) = one_step(state, hidden, key)
        np.testing.assert_array_equal(buf.action[t], action)
        np.testing.assert_allclose(buf.logits[t], logits, atol=1e-6)
        np.testing.assert_allclose(buf.value[t], value, atol=1e-6)
        np.testing.assert_allclose(buf.trunc_value[t], trunc, atol=1e-6)
    for k in hidden:
        np.testing.assert_allclose(ro.hidden[k], hidden[k], atol=1e-6)
    last = networks.value_step(ts.params, hidden["value"], nets.flatten_obs(state.obs, scale))[1]
    np.testing.assert_allclose(ro.last_value, last, atol=1e-6)


def test_sgd_data_are_the_rollouts_sequences(gru):
    """The data SGD draws from: each env's whole sequence in order, env-major, with the hidden
    state the rollout began with."""
    buf, data = gru.ro.buffer, gru.data
    assert data.obs.shape == (N, ROLL, buf.obs.shape[-1])
    np.testing.assert_array_equal(data.obs, np.swapaxes(buf.obs, 0, 1))
    np.testing.assert_array_equal(data.done, np.swapaxes(buf.done, 0, 1))
    jax.tree.map(np.testing.assert_array_equal, data.hidden, gru.ts.hidden)


def first_minibatch(gru) -> losses.SequenceMinibatch:
    """The first epoch's first minibatch of the first iteration, as `learning.sgd` draws it."""
    k_sgd = jax.random.split(gru.ts.rng, 3)[2]
    epoch_key = jax.random.split(k_sgd, gru.config.ppo.num_sgd_epochs)[0]
    order = learning.minibatch_order(jp.ones((N,), bool), epoch_key)[:SEQS]
    return jax.tree.map(lambda x: x[order], gru.data)


def test_learner_recomputes_the_rollouts_log_probs(gru):
    """Before any update, the networks re-run over the first minibatch's sequences from their
    first hidden state, with the resets at the recorded dones, give the log-probs and values the
    rollout recorded: the ratio is 1 and the KL 0."""
    mb = first_minibatch(gru)
    assert (np.asarray(mb.done).sum(axis=1) > 0).all()  # resets inside every sequence
    x, done = jp.swapaxes(mb.obs, 0, 1), jp.swapaxes(mb.done, 0, 1)
    logits, value = gru.unroll(gru.ts.params, mb.hidden, x, done)
    logp = jax.nn.log_softmax(jp.swapaxes(logits, 0, 1))
    np.testing.assert_allclose(logp, mb.behaviour_logp, atol=1e-5)
    np.testing.assert_allclose(jp.swapaxes(value, 0, 1), mb.value_old, atol=1e-6)
    _, stats = losses.sequence_loss(
        gru.ts.params, gru.trainer.networks, mb, jp.float32(0.2), **LOSS_ARGS
    )
    assert abs(float(stats["kl"])) < 1e-6


def reference_loss(params, networks, mb, kl_coeff):
    """The PPO loss of `mb`, its networks run by a Python loop over t, one `step` of the cell
    at a time, the hidden state zeroed after each done; the loss written out again."""
    hidden, logits, values = mb.hidden, [], []
    for t in range(mb.obs.shape[1]):
        hidden, lg, v = networks.step(params, hidden, mb.obs[:, t])
        logits.append(lg)
        values.append(v)
        keep = 1.0 - mb.done[:, t, None]
        hidden = {k: h * keep for k, h in hidden.items()}
    logp = jax.nn.log_softmax(jp.stack(logits, axis=1))  # (M, T, A)
    value = jp.stack(values, axis=1)  # (M, T)
    a = LOSS_ARGS
    hot = jax.nn.one_hot(mb.action, logp.shape[-1])
    ratio = jp.exp(jp.sum(hot * (logp - mb.behaviour_logp), axis=-1))
    adv = mb.advantage
    clipped = jp.clip(ratio, 1 - a["clip_param"], 1 + a["clip_param"])
    surrogate = jp.minimum(adv * ratio, adv * clipped)
    old = mb.behaviour_logp
    kl = jp.sum(jp.exp(old) * (old - logp), axis=-1)
    ent = -jp.sum(jp.exp(logp) * logp, axis=-1)
    v_clip = mb.value_old + jp.clip(value - mb.value_old, -a["vf_clip_param"], a["vf_clip_param"])
    vf = jp.maximum(jp.square(value - mb.value_target), jp.square(v_clip - mb.value_target))
    terms = -surrogate + kl_coeff * kl + a["vf_loss_coeff"] * vf - a["entropy_coeff"] * ent
    return jp.mean(terms), {"policy_loss": jp.mean(-surrogate), "vf_loss": jp.mean(vf)}


def test_scanned_loss_equals_the_step_by_step_loss(gru):
    """`losses.sequence_loss` (one scan over T) of the first minibatch, at the params after
    the iteration learned from it (so the ratio, its clip and the KL are not trivial), equals
    the loss recomputed step by step; its gradient reaches the recurrent weights."""
    mb, params, networks = first_minibatch(gru), gru.later.params, gru.trainer.networks
    kl_coeff = jp.float32(0.2)
    scanned = functools.partial(losses.sequence_loss, networks=networks, **LOSS_ARGS)
    (total, stats), grad = jax.jit(jax.value_and_grad(scanned, has_aux=True))(
        params, batch=mb, kl_coeff=kl_coeff
    )
    looped = functools.partial(reference_loss, networks=networks)
    ref, ref_stats = jax.jit(looped)(params, mb=mb, kl_coeff=kl_coeff)
    assert float(stats["kl"]) > 1e-6  # the params moved away from the behaviour policy
    np.testing.assert_allclose(total, ref, rtol=1e-5, atol=1e-7)
    for k in ref_stats:
        np.testing.assert_allclose(stats[k], ref_stats[k], rtol=1e-5, atol=1e-7)
    for net in ("policy", "value"):
        recurrent = grad[net]["GRUCell_0"]["hr"]["kernel"]
        assert float(jp.abs(recurrent).max()) > 0  # backpropagated through time


def test_the_hidden_state_resets_after_a_done(gru):
    """A done at step 4 of env 0: its next outputs are those of a fresh start on the same
    observations; env 1, without a done, remembers (its outputs differ from a fresh start's)."""
    params, unroll = gru.later.params, gru.unroll
    x = jax.random.uniform(jax.random.PRNGKey(1), (ROLL, SEQS, gru.data.obs.shape[-1]))
    start = gru.trainer.networks.initial_hidden((SEQS,))
    logits, value = unroll(params, start, x, jp.zeros((ROLL, SEQS)).at[4, 0].set(1.0))
    later = jp.concatenate([x[5:], x[:5]])  # steps 5.. first, the same shapes: no new compile
    fresh_logits, fresh_value = unroll(params, start, later, jp.zeros((ROLL, SEQS)))
    np.testing.assert_allclose(logits[5:, 0], fresh_logits[:-5, 0], atol=1e-7)
    np.testing.assert_allclose(value[5:, 0], fresh_value[:-5, 0], atol=1e-7)
    assert float(jp.abs(logits[5:, 1] - fresh_logits[:-5, 1]).max()) > 1e-6
    assert float(jp.abs(value[5:, 1] - fresh_value[:-5, 1]).max()) > 1e-6


def test_params_layout_and_no_memory_state_without_memory():
    """A GRU network's params: the MLP's Dense layers with the cell between hidden and output;
    without memory the state has no hidden leaf (the checkpoint format is as before)."""
    networks = nets.make_recurrent_networks(15, (16,), GRU)
    shapes = jax.eval_shape(functools.partial(networks.init, obs_size=110), jax.random.PRNGKey(0))
    policy = jax.tree.map(lambda s: s.shape, shapes["policy"])
    assert policy["Dense_0"]["kernel"] == (110, 16) and policy["Dense_1"]["kernel"] == (GRU, 15)
    assert policy["GRUCell_0"]["ir"]["kernel"] == (16, GRU)
    assert policy["GRUCell_0"]["hr"]["kernel"] == (GRU, GRU)
    plain = T.make_trainer(fast_fake_config(), truncating_fake_env())
    assert jax.eval_shape(plain.init, jax.random.PRNGKey(0)).hidden is None


@pytest.mark.parametrize(
    "changes, field, allowed",
    [
        ({"ppo_memory": "lstm"}, "memory", "one of ('none', 'gru')"),
        ({"ppo_gru_size": 0}, "gru_size", "an int > 0"),
        ({"batch_mode": "complete_episodes"}, "batch_mode", "truncate_episodes with ppo.memory"),
        ({"ppo_minibatch_size": 18}, "ppo.minibatch_size", "a multiple of the rollout length"),
        ({"ppo_minibatch_size": 36}, "ppo.minibatch_size", f"divide num_envs={N}"),
        ({"devices": 4}, "ppo.minibatch_size", "devices x processes = 4"),
    ],
)
def test_config_checks(changes, field, allowed):
    """Each bad value raises a ConfigError naming its field and what it allows."""
    ppo = {k[4:]: v for k, v in changes.items() if k.startswith("ppo_")}
    rest = {k: v for k, v in changes.items() if not k.startswith("ppo_")}
    with pytest.raises(
        C.ConfigError, match=re.escape(f".{field} must be ") + ".*" + re.escape(allowed)
    ):
        gru_config(**ppo).replace(**rest)


def test_config_round_trips_and_maps_minibatches():
    """memory and gru_size survive config.json's dict; a minibatch of 24 steps is 2 whole
    12-step sequences, 2 minibatches of the 4 envs, as many as the steps' 48 / 24."""
    config = gru_config(gru_size=5)
    again = C.TrainConfig.from_dict(config.to_dict())
    assert again == config and (again.ppo.memory, again.ppo.gru_size) == ("gru", 5)
    assert (config.rollout_length, config.sequences_per_minibatch) == (ROLL, SEQS)
    assert config.train_batch_size // config.ppo.minibatch_size == N // SEQS
