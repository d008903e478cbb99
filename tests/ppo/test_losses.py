"""The RLlib 1.x PPO loss terms against hand-computed values, the KL rule, standardisation."""

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl.ppo import losses
from uav_rl.ppo import networks as nets


class LinearNets:
    """Stand-in networks: the params are the logits (M, A) and values (M,) themselves."""

    def logits(self, params, x):
        return params["logits"]

    def value(self, params, x):
        return params["value"]


def softmax(z):
    e = np.exp(z - z.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def minibatch(b):
    """`losses.Minibatch` of the dict `b`, whose behaviour policy is given by its logits."""
    rest = {k: v for k, v in b.items() if k != "behaviour_logits"}
    return losses.Minibatch(**rest, behaviour_logp=jax.nn.log_softmax(b["behaviour_logits"]))


def reference(logits, value, b, kl_coeff, clip, vf_clip, vf_coeff, ent_coeff):
    p_new, p_old = softmax(logits), softmax(b["behaviour_logits"])  # the old policy's logits
    idx = np.arange(len(b["action"]))
    ratio = p_new[idx, b["action"]] / p_old[idx, b["action"]]
    a = b["advantage"]
    surrogate = np.minimum(a * ratio, a * np.clip(ratio, 1 - clip, 1 + clip))
    kl = np.sum(p_old * (np.log(p_old) - np.log(p_new)), -1)
    ent = -np.sum(p_new * np.log(p_new), -1)
    v_old, r = b["value_old"], b["value_target"]
    vf = np.maximum((value - r) ** 2, (v_old + np.clip(value - v_old, -vf_clip, vf_clip) - r) ** 2)
    total = np.mean(-surrogate + kl_coeff * kl + vf_coeff * vf - ent_coeff * ent)
    return total, np.mean(-surrogate), np.mean(vf), np.mean(kl), np.mean(ent)


@pytest.mark.parametrize("seed", [0, 1])
def test_loss_terms_match_hand_computation(seed):
    rng = np.random.default_rng(seed)
    M, A = 16, 15
    logits = rng.normal(size=(M, A)).astype(np.float32)
    value = rng.normal(scale=20.0, size=M).astype(np.float32)
    b = {
        "obs": np.zeros((M, 3), np.float32),
        "action": rng.integers(0, A, M).astype(np.int32),
        # old logits near the new ones so some ratios fall inside and some outside the clip
        "behaviour_logits": (logits + rng.normal(scale=0.5, size=(M, A))).astype(np.float32),
        "value_old": (value + rng.normal(scale=15.0, size=M)).astype(np.float32),
        "advantage": rng.normal(size=M).astype(np.float32),
        "value_target": rng.normal(scale=20.0, size=M).astype(np.float32),
    }
    hyper = dict(clip_param=0.3, vf_clip_param=10.0, vf_loss_coeff=0.7, entropy_coeff=0.05)
    total, stats = losses.ppo_loss(
        {"logits": logits, "value": value},
        LinearNets(),
        minibatch(b),
        jp.float32(0.2),
        **hyper,
    )
    ref = reference(logits, value, b, 0.2, 0.3, 10.0, 0.7, 0.05)
    got = [total] + [stats[k] for k in ("policy_loss", "vf_loss", "kl", "entropy")]
    np.testing.assert_allclose(np.array(got), np.array(ref), rtol=2e-5, atol=1e-5)
    assert float(stats["total_loss"]) == pytest.approx(float(total))


def test_ratio_one_gradient_is_advantage_weighted_logp():
    # At ratio 1 (new == old), d(-surrogate)/d logits = -mean(A * d logp(a)/d logits).
    logits = jp.array([[0.1, -0.3, 0.2], [0.5, 0.0, -0.5]])
    b = losses.Minibatch(
        obs=jp.zeros((2, 1)),
        action=jp.array([2, 0]),
        behaviour_logp=jax.nn.log_softmax(logits),
        value_old=jp.zeros(2),
        advantage=jp.array([1.5, -0.5]),
        value_target=jp.zeros(2),
    )
    hyper = dict(clip_param=0.3, vf_clip_param=10.0, vf_loss_coeff=1.0, entropy_coeff=0.0)
    f = lambda lg: losses.ppo_loss(
        {"logits": lg, "value": jp.zeros(2)}, LinearNets(), b, 0.0, **hyper
    )[0]
    g = jax.grad(f)(logits)
    dlogp = jax.grad(lambda lg: jp.sum(b.advantage * nets.log_prob(lg, b.action)))(logits)
    np.testing.assert_allclose(g, -dlogp / 2, rtol=1e-6)


@pytest.mark.parametrize(
    ("kl", "expected"),
    [(0.03, 0.3), (0.021, 0.3), (0.02, 0.2), (0.01, 0.2), (0.005, 0.2), (0.004, 0.1)],
)
def test_adaptive_kl(kl, expected):
    assert float(losses.update_kl_coeff(jp.float32(0.2), jp.float32(kl), 0.01)) == pytest.approx(
        expected
    )


def test_standardize_over_mask_only():
    x = jp.array([1.0, 2.0, 3.0, 100.0])
    mask = jp.array([True, True, True, False])
    z = np.asarray(losses.standardize(x, mask))
    np.testing.assert_allclose(z[:3], (np.array([1, 2, 3]) - 2) / np.std([1, 2, 3]), rtol=1e-6)
    assert z[3] == 0.0
    # a constant batch divides by RLlib's floor 1e-4, not 0
    assert np.all(np.isfinite(losses.standardize(jp.ones(4), jp.ones(4, bool))))


def test_categorical_helpers():
    logits = jp.array([[0.0, 1.0, 2.0]])
    p = softmax(np.asarray(logits))
    assert float(nets.entropy(logits)[0]) == pytest.approx(-np.sum(p * np.log(p)), rel=1e-6)
    assert float(nets.kl_divergence(logits, logits)[0]) == pytest.approx(0.0, abs=1e-7)
    assert int(nets.sample_action(jax.random.PRNGKey(0), logits, deterministic=True)[0]) == 2
    draws = nets.sample_action(jax.random.PRNGKey(1), jp.repeat(logits, 4000, 0))
    np.testing.assert_allclose(np.bincount(draws, minlength=3) / 4000, p[0], atol=0.03)
