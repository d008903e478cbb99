"""PPOConfig / TrainConfig validation names the field and what it allows; presets."""

import dataclasses

import pytest

import uav_rl
from uav_rl.ppo import config as C

BAD_PPO = [
    ({"lr": 0.0}, "lr", "> 0"),
    ({"lr": float("nan")}, "lr", "> 0"),
    ({"gamma": 1.5}, "gamma", "[0, 1]"),
    ({"gae_lambda": -0.1}, "gae_lambda", "[0, 1]"),
    ({"clip_param": -0.3}, "clip_param", "> 0"),
    ({"num_sgd_epochs": 0}, "num_sgd_epochs", "int > 0"),
    ({"minibatch_size": 12.5}, "minibatch_size", "int > 0"),
    ({"kl_coeff": -1.0}, "kl_coeff", ">= 0"),
    ({"entropy_coeff": -0.01}, "entropy_coeff", ">= 0"),
    ({"grad_clip": 0.0}, "grad_clip", "None or"),
    ({"hidden_sizes": ()}, "hidden_sizes", "non-empty tuple"),
    ({"hidden_sizes": (256, -1)}, "hidden_sizes", "ints > 0"),
    ({"distance_scale_m": 0}, "distance_scale_m", "> 0"),
    ({"reward_scale": -1.0}, "reward_scale", "> 0"),
    ({"encoder": "rnn"}, "encoder", "one of ('mlp', 'cnn')"),
    ({"cnn_channels": ()}, "cnn_channels", "non-empty tuple"),
    ({"cnn_channels": [32, 64, 64]}, "cnn_channels", "tuple of ints > 0"),
    ({"cnn_kernels": (8, 0, 3)}, "cnn_kernels", "ints > 0"),
    ({"cnn_strides": (4, 2.0, 1)}, "cnn_strides", "ints > 0"),
    ({"cnn_kernels": (8, 4)}, "cnn_kernels", "one int per conv layer, 3"),
    ({"cnn_strides": (4, 2, 1, 1)}, "cnn_strides", "one int per conv layer, 3"),
]

BAD_TRAIN = [
    ({"num_envs": 0}, "num_envs", "int > 0"),
    ({"checkpoint_min_interval_s": -1.0}, "checkpoint_min_interval_s", ">= 0"),
    ({"checkpoint_min_interval_s": float("inf")}, "checkpoint_min_interval_s", ">= 0"),
    ({"num_envs": -3}, "num_envs", "int > 0"),
    ({"num_seeds": 0}, "num_seeds", "int > 0"),
    ({"seed": -1}, "seed", ">= 0"),
    ({"train_batch_size": 0}, "train_batch_size", "int > 0"),
    ({"batch_mode": "episodes"}, "batch_mode", "one of"),
    ({"max_iterations": 0}, "max_iterations", "int > 0"),
    ({"max_env_steps": -5}, "max_env_steps", "None or an int > 0"),
    ({"stop_goal_rate": 1.5}, "stop_goal_rate", "[0, 1]"),
    ({"stop_patience": -1}, "stop_patience", ">= 0"),
    ({"eval_episodes": -1}, "eval_episodes", ">= 0"),
    ({"bootstrap_truncated": 1}, "bootstrap_truncated", "a bool"),
    (
        {"batch_mode": "truncate_episodes", "num_envs": 3, "train_batch_size": 100},
        "train_batch_size",
        "multiple of num_envs=3",
    ),
    ({"train_batch_size": 64}, "ppo.minibatch_size", "<= train_batch_size=64"),
]


@pytest.mark.parametrize(("kwargs", "field", "allowed"), BAD_PPO)
def test_bad_ppo_values_name_the_field(kwargs, field, allowed):
    with pytest.raises(C.ConfigError, match=rf"PPOConfig\.{field} must be") as e:
        C.PPOConfig(**kwargs)
    assert allowed in str(e.value) and e.value.field == field
    assert isinstance(e.value, ValueError)


@pytest.mark.parametrize(("kwargs", "field", "allowed"), BAD_TRAIN)
def test_bad_train_values_name_the_field(kwargs, field, allowed):
    with pytest.raises(C.ConfigError, match=rf"TrainConfig\.{field} must be") as e:
        C.TrainConfig(**kwargs)
    assert allowed in str(e.value) and e.value.field == field


def test_paper_preset_is_rllib_defaults_with_the_papers_batch():
    cfg = C.paper()
    p = cfg.ppo
    assert (p.lr, p.gamma, p.gae_lambda, p.clip_param) == (5e-5, 0.99, 1.0, 0.3)
    assert (p.num_sgd_epochs, p.minibatch_size) == (30, 128)
    assert (p.kl_coeff, p.kl_target, p.vf_clip_param, p.vf_loss_coeff) == (0.2, 0.01, 10.0, 1.0)
    assert (p.entropy_coeff, p.grad_clip, p.hidden_sizes) == (0.0, None, (256, 256))
    assert p.reward_scale == 1.0
    assert cfg.batch_mode == "complete_episodes" and cfg.train_batch_size == 10_000
    assert not cfg.bootstrap_truncated
    assert (cfg.stop_goal_rate, cfg.stop_patience) == (0.8, 5)


def test_fast_preset_and_lookup():
    cfg = C.preset("fast")
    assert cfg.batch_mode == "truncate_episodes" and cfg.bootstrap_truncated
    assert cfg.num_envs >= 1024 and cfg.train_batch_size % cfg.num_envs == 0
    assert cfg.ppo.entropy_coeff > 0 and cfg.ppo.lr > C.paper().ppo.lr
    with pytest.raises(C.ConfigError, match="one of"):
        C.preset("slow")


def test_presets_set_the_envs_substep_unroll(env):
    """The fast and worlds presets compile the env step's substep loop once per substep
    (`EnvConfig.substep_unroll` 1, `preset_env`), the paper preset two at a time; the trainer's
    env and the evaluation's are the env they are given, compile options included."""
    from uav_rl.ppo.train import make_trainer
    from uav_rl.runs import loop

    unroll = [C.preset_env(name).substep_unroll for name in ("fast", "worlds", "paper")]
    assert unroll == [1, 1, 2] and C.preset_env("fast", env.config.replace(split="test")) == (
        env.config.replace(split="test", substep_unroll=1)
    )
    with pytest.raises(C.ConfigError, match="preset must be one of"):
        C.preset_env("slow")
    fast_env = uav_rl.make_env(C.preset_env("fast"))
    ppo = dataclasses.replace(C.fast().ppo, minibatch_size=64)
    trainer = make_trainer(C.fast().replace(num_envs=8, train_batch_size=64, ppo=ppo), fast_env)
    assert trainer.env.env == fast_env and env.config.substep_unroll == 2
    tested = loop.test_env(fast_env, trainer.config)
    assert tested.config == fast_env.config.replace(split="test")
    assert "substep_unroll" not in C.TrainConfig().to_dict()


def test_dict_round_trip():
    small = dataclasses.replace(
        C.camera().ppo, cnn_channels=(4, 8), cnn_kernels=(4, 3), cnn_strides=(2, 1)
    )
    for cfg in (C.paper(), C.fast(), C.camera(), C.camera().replace(ppo=small)):
        assert C.TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_conv_shapes_and_the_image_they_refuse():
    """No padding: n pixels -> (n - kernel) // stride + 1 per layer, rows and columns apart;
    a kernel larger than what the strides before it left is refused, naming cnn_kernels, the
    image, the layer and the strides."""
    cnn = C.PPOConfig(encoder="cnn")
    assert cnn.conv_shapes(64, 64) == ((15, 15, 32), (6, 6, 64), (4, 4, 64))
    assert cnn.conv_shapes(48, 64) == ((11, 15, 32), (4, 6, 64), (2, 4, 64))  # a camera's 3:4
    assert cnn.conv_shapes(36, 36) == ((8, 8, 32), (3, 3, 64), (1, 1, 64))  # the least square
    for rows, cols, size, layer in [(9, 12, "1x2", 2), (35, 64, "2x6", 3), (7, 64, "7x64", 1)]:
        with pytest.raises(C.ConfigError) as e:
            cnn.check_image(rows, cols)
        assert e.value.field == "cnn_kernels" and e.value.value == (8, 4, 3)
        assert f"the {rows}x{cols} depth image is {size} pixels at layer {layer} of 3" in str(
            e.value
        )
        assert "cnn_strides (4, 2, 1)" in str(e.value)
    C.PPOConfig().check_image(9, 12)  # the mlp encoder: any image


def test_camera_preset_is_worlds_with_a_cnn_on_64x64_random_worlds():
    """camera: the worlds learner with the cnn encoder (Nature DQN's layers); its env a 64x64
    image on random worlds, compiled as fast's. The other presets keep the mlp encoder and the
    env they had: paper's is EnvConfig() itself."""
    cam, worlds = C.preset("camera"), C.preset("worlds")
    assert cam.ppo == dataclasses.replace(worlds.ppo, encoder="cnn")
    assert cam.replace(ppo=worlds.ppo) == worlds
    p = cam.ppo
    assert (p.cnn_channels, p.cnn_kernels, p.cnn_strides) == ((32, 64, 64), (8, 4, 3), (4, 2, 1))
    env = C.preset_env("camera")
    assert env == uav_rl.EnvConfig(
        substep_unroll=1, image_rows=64, image_cols=64, world=uav_rl.FAMILIES["random"]
    )
    assert env.obs_size == 64 * 64 + 2
    cam.ppo.check_image(env.image_rows, env.image_cols)
    for name in ("paper", "fast", "worlds"):
        assert C.preset(name).ppo.encoder == "mlp"
    assert C.preset_env("paper") == uav_rl.EnvConfig()
    assert C.preset_env("fast") == C.preset_env("worlds") == uav_rl.EnvConfig(substep_unroll=1)
    assert C.PRESETS == tuple(C.PRESET_FNS) == tuple(C.PRESET_ENV)


def test_general_preset_is_worlds_on_the_mix_under_every_imperfection():
    from uav_rl.config import RANDOMISATION_FIELDS, REALISTIC

    general, worlds = C.preset("general"), C.preset("worlds")
    assert general == worlds.replace(max_iterations=600, stop_goal_rate=0.95)
    env = C.preset_env("general")
    assert env.world == uav_rl.FAMILIES["mix"] and env.obs_prev_action
    assert {k: getattr(env, k) for k in REALISTIC} == REALISTIC
    assert set(REALISTIC) <= set(RANDOMISATION_FIELDS)
    assert env.depth_noisy and env.airframe_randomised and env.camera_randomized
    assert env.obs_delayed and env.action_delayed and env.control_jitter_substeps == 1
    ideal = env.ideal()  # the same task and observation, every imperfection off
    assert ideal == uav_rl.EnvConfig(substep_unroll=1, world=env.world, obs_prev_action=True)
    assert uav_rl.EnvConfig.from_dict(env.to_dict()) == env


def test_frozen():
    with pytest.raises(AttributeError):
        C.paper().num_envs = 3
