"""The `fast` preset's learner options, each against a reference: global-norm gradient clipping
(NumPy clip then Adam), value targets scaled by `reward_scale` (reported returns raw), no KL term
at kl_coeff 0 (exactly kl_coeff KL above 0), the entropy bonus (exactly -entropy_coeff H) and no
value clipping (vf_clip_param 1e9)."""

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl.ppo import config as C
from uav_rl.ppo import losses
from uav_rl.ppo import train as T

FAST = C.fast().ppo


def test_fast_preset_turns_the_options_on():
    paper = C.paper().ppo
    assert (FAST.grad_clip, FAST.reward_scale, FAST.kl_coeff) == (0.5, 0.01, 0.0)
    assert (FAST.entropy_coeff, FAST.vf_clip_param) == (0.01, 1e9)
    assert (paper.grad_clip, paper.reward_scale, paper.entropy_coeff) == (None, 1.0, 0.0)
    assert paper.kl_coeff > 0


# --- grad_clip ---


def np_adam(grads, lr, eps, clip=None, b1=0.9, b2=0.999):
    """Params after each Adam step (from zeros) on the gradients `grads` [steps] of {name: array},
    each first scaled to global norm <= `clip` (over all arrays together), as
    optax.clip_by_global_norm does."""
    m = {k: 0.0 for k in grads[0]}
    v = {k: 0.0 for k in grads[0]}
    p = {k: np.zeros_like(g, np.float64) for k, g in grads[0].items()}
    out = []
    for t, g in enumerate(grads, 1):
        g = {k: np.asarray(x, np.float64) for k, x in g.items()}
        if clip is not None:
            norm = np.sqrt(sum(np.sum(x**2) for x in g.values()))
            g = {k: x * min(1.0, clip / norm) for k, x in g.items()}
        for k, x in g.items():
            m[k] = b1 * m[k] + (1 - b1) * x
            v[k] = b2 * v[k] + (1 - b2) * x**2
            m_hat, v_hat = m[k] / (1 - b1**t), v[k] / (1 - b2**t)
            p[k] = p[k] - lr * m_hat / (np.sqrt(v_hat) + eps)
        out.append(dict(p))
    return out


def test_grad_clip_is_a_global_norm_clip_before_adam():
    rng = np.random.default_rng(0)
    shapes = {"a": (3, 4), "b": (5,)}
    # a huge gradient, one below the clip, one above: Adam's first step is ~lr sign(g) either
    # way, but the huge one, unclipped, would swamp the second moment of the steps after it
    norms = [1e4, 0.2, 3.0]
    grads = []
    for norm in norms:
        g = {k: rng.normal(size=s) for k, s in shapes.items()}
        scale = norm / np.sqrt(sum(np.sum(x**2) for x in g.values()))
        grads.append({k: (x * scale).astype(np.float32) for k, x in g.items()})
    opt = T.make_optimizer(FAST)
    params = {k: jp.zeros(s, jp.float32) for k, s in shapes.items()}
    state = opt.init(params)
    got = []
    for g in grads:
        updates, state = opt.update(g, state, params)
        params = jax.tree.map(jp.add, params, updates)
        got.append(params)
    want = np_adam(grads, FAST.lr, FAST.adam_eps, clip=FAST.grad_clip)
    unclipped = np_adam(grads, FAST.lr, FAST.adam_eps)
    for g, w in zip(got, want, strict=True):
        for k in shapes:
            np.testing.assert_allclose(g[k], w[k], rtol=1e-4, atol=1e-9)

    # the clip shows only from the second step on, where it changes each update by ~lr
    def step(params, i):
        before = params[i - 1] if i else {k: 0.0 for k in shapes}
        return np.concatenate([np.ravel(params[i][k] - before[k]) for k in shapes])

    assert np.allclose(step(want, 0), step(unclipped, 0), rtol=1e-4)
    for i in (1, 2):
        assert np.abs(step(want, i) - step(unclipped, i)).max() > 0.5 * FAST.lr
    # and no clip at all without grad_clip (the paper's)
    opt = T.make_optimizer(C.paper().ppo)
    params = {k: jp.zeros(s, jp.float32) for k, s in shapes.items()}
    state = opt.init(params)
    for g in grads:
        updates, state = opt.update(g, state, params)
        params = jax.tree.map(jp.add, params, updates)
    want = np_adam(grads, C.paper().ppo.lr, C.paper().ppo.adam_eps)[-1]
    for k in shapes:
        np.testing.assert_allclose(params[k], want[k], rtol=1e-4, atol=1e-12)


def test_trainer_steps_the_clipped_optimizer(fast_probe):
    # the trainer's optimizer state is that of make_optimizer's clip-then-Adam chain
    abstract = jax.eval_shape(fast_probe.init, jax.random.PRNGKey(0))
    reference = T.make_optimizer(fast_probe.config.ppo).init(abstract.params)
    assert jax.tree.structure(abstract.opt_state) == jax.tree.structure(reference)
    unclipped = T.make_optimizer(C.paper().ppo).init(abstract.params)
    assert jax.tree.structure(abstract.opt_state) != jax.tree.structure(unclipped)


# --- reward_scale ---


def zero_values(params):
    """`params` with the value net's output layer zeroed: V = 0 everywhere."""
    value = dict(params["value"])
    last = max(value, key=lambda name: int(name.rsplit("_", 1)[1]))  # flax's Dense_<i>
    value[last] = jax.tree.map(jp.zeros_like, value[last])
    return {**params, "value": value}


def test_value_targets_scale_with_reward_scale(fast_probe):
    cfg = fast_probe.config
    ppo = cfg.ppo
    assert ppo.reward_scale == FAST.reward_scale
    ts = fast_probe.init(jax.random.PRNGKey(1))
    ts = ts.replace(params=zero_values(ts.params))
    _, metrics, data, r = jax.device_get(fast_probe.probe(ts))
    rows, n = fast_probe.trainer.buffer_rows, cfg.num_envs
    reward, done = np.asarray(r.buffer.reward, np.float64), np.asarray(r.buffer.done) > 0
    # with V = 0 (bootstraps too) a target is the scaled sum of (gamma lam)^l r over the rest of
    # the episode in the batch
    raw = np.zeros((rows, n))
    acc = np.zeros(n)
    for t in reversed(range(rows)):
        acc = reward[t] + ppo.gamma * ppo.gae_lambda * np.where(done[t], 0.0, acc)
        raw[t] = acc
    assert np.all(raw >= 1)  # raw rewards are 1 + action / 100
    np.testing.assert_allclose(
        np.asarray(data.value_target).reshape(rows, n), ppo.reward_scale * raw, rtol=1e-5
    )
    # the reported return stays raw (the fake's episode return is its length)
    assert float(metrics["mean_return"]) == pytest.approx(float(metrics["mean_episode_length"]))
    assert float(metrics["mean_return"]) > 1


# --- kl_coeff, entropy_coeff, vf_clip_param: the loss on a stand-in network ---


class LinearNets:
    """Stand-in networks: the params are the logits (M, A) and values (M,) themselves."""

    def logits(self, params, x):
        return params["logits"]

    def value(self, params, x):
        return params["value"]


def np_log_softmax(z):
    z = np.asarray(z, np.float64)
    z = z - z.max(-1, keepdims=True)
    return z - np.log(np.exp(z).sum(-1, keepdims=True))


@pytest.fixture(scope="module")
def case():
    """Params, minibatch and the NumPy terms (surrogate, KL, entropy, value errors) per step."""
    rng = np.random.default_rng(0)
    m, a = 32, 15
    logits = rng.normal(size=(m, a)).astype(np.float32)
    # O(1) terms, so float32 resolves differences of totals to ~1e-7
    value = rng.normal(size=m).astype(np.float32)
    b = losses.Minibatch(
        obs=np.zeros((m, 3), np.float32),
        action=rng.integers(0, a, m).astype(np.int32),
        behaviour_logp=np_log_softmax(logits + rng.normal(scale=0.5, size=(m, a))).astype(
            np.float32
        ),
        value_old=(value + rng.normal(scale=2.0, size=m)).astype(np.float32),
        advantage=rng.normal(size=m).astype(np.float32),
        value_target=(value + rng.normal(size=m)).astype(np.float32),
    )
    lp_new, lp_old = np_log_softmax(logits), b.behaviour_logp.astype(np.float64)
    idx = np.arange(m)
    ratio = np.exp(lp_new[idx, b.action] - lp_old[idx, b.action])
    adv = b.advantage.astype(np.float64)
    clip = FAST.clip_param
    terms = dict(
        surrogate=np.minimum(adv * ratio, adv * np.clip(ratio, 1 - clip, 1 + clip)),
        kl=np.sum(np.exp(lp_old) * (lp_old - lp_new), -1),
        entropy=-np.sum(np.exp(lp_new) * lp_new, -1),
        vf=(value.astype(np.float64) - b.value_target) ** 2,
    )
    return {"logits": logits, "value": value}, b, terms


def loss(case, kl_coeff, **overrides):
    params, b, _ = case
    hyper = dict(
        clip_param=FAST.clip_param,
        vf_clip_param=FAST.vf_clip_param,
        vf_loss_coeff=FAST.vf_loss_coeff,
        entropy_coeff=FAST.entropy_coeff,
    )
    total, stats = losses.ppo_loss(
        params, LinearNets(), b, jp.float32(kl_coeff), **{**hyper, **overrides}
    )
    return float(total), {k: float(v) for k, v in stats.items()}


def test_kl_coeff_zero_has_no_kl_term(case, fast_probe):
    _, _, x = case
    assert np.mean(x["kl"]) > 0.05  # the policies differ
    c = FAST
    no_kl = np.mean(-x["surrogate"] + c.vf_loss_coeff * x["vf"] - c.entropy_coeff * x["entropy"])
    total, _ = loss(case, c.kl_coeff)
    assert total == pytest.approx(no_kl, rel=1e-5)
    for k in (0.2, 1.5):
        assert loss(case, k)[0] - total == pytest.approx(k * np.mean(x["kl"]), rel=1e-4)
    # and the trainer's KL weight stays 0 (no adaptation)
    new, metrics, _, _ = fast_probe.probe(fast_probe.init(jax.random.PRNGKey(2)))
    assert float(new.kl_coeff) == 0.0 and float(metrics["kl_coeff"]) == 0.0


def test_entropy_bonus_is_exactly_minus_coeff_entropy(case):
    _, _, x = case
    without, _ = loss(case, FAST.kl_coeff, entropy_coeff=0.0)
    for coeff in (FAST.entropy_coeff, 0.5):
        with_bonus, stats = loss(case, FAST.kl_coeff, entropy_coeff=coeff)
        assert stats["entropy"] == pytest.approx(np.mean(x["entropy"]), rel=1e-5)
        assert with_bonus - without == pytest.approx(-coeff * np.mean(x["entropy"]), rel=1e-4)


def test_no_value_clipping(case):
    _, _, x = case
    _, stats = loss(case, FAST.kl_coeff)
    assert stats["vf_loss"] == pytest.approx(np.mean(x["vf"]), rel=1e-5)
    # a clip that binds on this batch would change it
    _, clipped = loss(case, FAST.kl_coeff, vf_clip_param=0.5)
    assert clipped["vf_loss"] > 1.1 * stats["vf_loss"]
