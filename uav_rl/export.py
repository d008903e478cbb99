"""Export a trained policy network as ONNX: `python -m uav_rl.export RUN [--out policy.onnx]
[--seed-index 0] [--step N]`, for flying it outside JAX (onnxruntime, an onboard runtime).

RUN is a run directory written by `python -m uav_rl.train` or a shipped policy
(`pretrained:fast`, `pretrained:general`, `pretrained:random`). The model maps the flat float32
observation `obs` (batch, D) to the action logits `logits` (batch, A), the batch dimension
dynamic; the deterministic policy is their argmax (as `uav_rl.runs.policies.load_policy`). The
conversion is jax2onnx's trace of the policy network's own `apply` (`uav_rl/ppo/networks.py`:
tanh hidden layers, linear output, after the conv layers of a cnn encoder over the depth image
taken from the flat observation), so the graph is that function, not a re-implementation of it.

A run with memory (`PPOConfig.memory` gru) exports one step of its policy network: inputs `obs`
(batch, D) and `hidden` (batch, G), outputs `logits` (batch, A) and `next_hidden` (batch, G).
The caller keeps the hidden state: zeros at an episode's start, then each step's
`next_hidden` fed back as the next step's `hidden` (`provenance.memory` says so in the file).

The flat observation is `ppo.networks.flatten_obs` of the env's observation dict; the model's
`metadata_props` say how to build it and what its output means, each as JSON:

    observation_layout  the flat vector's length and, per field in flattening order, its
                        offset, size, shape and scale (flat[offset:offset + size] =
                        obs[name].ravel() * scale); for the paper's env: depth (9, 12)
                        row-major at 0 (z-depth / max_range_m), heading () rad at 108,
                        distance () m / distance_scale_m at 109, and prev_action (A,) one-hot
                        at 110 where the run's env observes it
    action_table        [{index, forward_speed_m_s, yaw_rate_rad_s}] from the run's env config
    provenance          the source given and the directory it names, checkpoint step, seed
                        index, the network (hidden_sizes, encoder and a cnn's conv layers,
                        and memory: the GRU's hidden_size and its input and output names),
                        uav_rl version and commit of the exporter, and the run's own
                        provenance from its config.json

A bad argument (a missing run, one without checkpoints, an unknown shipped name, a seed index
or step the run does not have, an --out that cannot be written, a corrupt checkpoint: `--step
N`'s, or every one) exits with status 2 and one line before anything is compiled; nothing is
written then. A corrupt newest checkpoint is passed over for the one before, with a warning
line. The
file is written atomically (a temporary file beside --out, renamed over it).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import json
import logging
import pathlib
import sys
from collections.abc import Callable
from typing import Annotated, Any

import jax
import numpy as np
import tyro

from uav_rl import extras
from uav_rl.cli.flight import warn_skipped
from uav_rl.cli.parsing import description, fail, flags_of, parse_or_exit, registry
from uav_rl.cli.runs import check_output, check_run, missing_run
from uav_rl.config import EnvConfig
from uav_rl.env import observation_shapes
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import PPOConfig
from uav_rl.provenance import commit
from uav_rl.runs import checkpoint, files, policies

OPSET = 17
"""ONNX opset of the exported graph: the MLP needs only Gemm and Tanh, the cnn encoder Conv and
Relu besides with the shape ops around them (Slice, Reshape, Transpose, Concat), and an opset
(and IR version) a few years old keeps the file readable by the older runtimes of onboard
computers."""
INPUT, OUTPUT, BATCH = "obs", "logits", "batch"
"""Names of the model's input, its output and their dynamic first dimension."""
HIDDEN_IN, HIDDEN_OUT = "hidden", "next_hidden"
"""A recurrent policy's extra input (the hidden state the step starts from) and output (the one
the next step starts from)."""

_DESCRIPTIONS = {
    "depth": "z-depth image / max_range_m, in [0, 1] (1: nothing within max_range_m); row 0 is "
    "the top of the image, column 0 its left; raveled row-major",
    "heading": "signed angle from the quad's heading to the goal's bearing (rad), in (-pi, pi]",
    "distance": "distance from the quad's centre to the goal (m), times scale "
    "(1 / distance_scale_m)",
    "prev_action": "the previous action index, one-hot (all zeros on an episode's first step)",
}


@dataclasses.dataclass(frozen=True)
class Args:
    """Export one seed's policy network of a trained run as an ONNX model (obs -> logits), with
    the observation layout, the action table and provenance in its metadata."""

    run: Annotated[
        str | None,
        tyro.conf.Positional,
        tyro.conf.arg(metavar="RUN", help_behavior_hint="(required)"),
    ] = None
    """A run directory written by `python -m uav_rl.train`, or a shipped policy, pretrained:NAME
    (pretrained:fast, pretrained:general, pretrained:random)."""
    out: pathlib.Path = pathlib.Path("policy.onnx")
    """Where to write the ONNX model (replaced atomically if it exists)."""
    seed_index: int = 0
    """Which of the run's seeds (0 .. num_seeds - 1) to export."""
    step: int | None = None
    """Checkpoint step to export; default the newest."""


PROG = "python -m uav_rl.export"


def observation_layout(env_config: EnvConfig, ppo: PPOConfig) -> dict[str, Any]:
    """Where each observation field lies in the flat vector of `nets.flatten_obs`, found by
    flattening probes (one field all ones, the rest zeros) rather than restated, so the layout
    cannot drift from the flattening: {size, dtype, max_range_m, distance_scale_m, fields:
    [{name, offset, size, shape, scale, description}] in flattening order}."""
    shapes = observation_shapes(env_config)
    fields = []
    for name, shape in shapes.items():
        probe = {k: np.zeros(s, np.float32) for k, s in shapes.items()}
        probe[name] = np.ones(shape, np.float32)
        flat = np.asarray(nets.flatten_obs(probe, ppo.distance_scale_m))
        where = np.flatnonzero(flat)
        offset, size = int(where[0]), int(np.prod(shape, dtype=int))
        if where.size != size or where[-1] != offset + size - 1:
            raise AssertionError(f"flatten_obs does not lay {name} out contiguously")
        fields.append(
            {
                "name": name,
                "offset": offset,
                "size": size,
                "shape": list(shape),
                "scale": float(str(flat[offset])),  # float32's shortest digits
                "description": _DESCRIPTIONS[name],
            }
        )
    fields.sort(key=lambda f: f["offset"])
    return {
        "size": len(flat),
        "dtype": "float32",
        "max_range_m": env_config.max_range_m,
        "distance_scale_m": ppo.distance_scale_m,
        "fields": fields,
    }


def action_table(env_config: EnvConfig) -> list[dict[str, float]]:
    """[{index, forward_speed_m_s, yaw_rate_rad_s}] of every action, index = forward_index *
    len(yaw_rates) + yaw_index (the env's own table, `Env.__init__`)."""
    yaws = env_config.yaw_rates_rad_s
    return [
        {"index": i, "forward_speed_m_s": float(v), "yaw_rate_rad_s": float(yaws[i % len(yaws)])}
        for i, v in enumerate(np.repeat(env_config.forward_speeds_m_s, len(yaws)))
    ]


def _version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def export_model(
    source: str,
    seed_index: int = 0,
    step: int | None = None,
    skipped: Callable[[checkpoint.CorruptCheckpoint, int], None] | None = None,
):
    """The `onnx.ModelProto` of the policy network of run `source` (a run directory or a
    shipped name), seed `seed_index`, checkpoint `step` (default the newest, or given `skipped`
    the newest intact one: `checkpoint.restore_params_step`), with its metadata (module
    docstring; its provenance names the step read). ValueError for a seed index the run does
    not have, or params that do not fit the run's env config; CorruptCheckpoint (a ValueError)
    where the checkpoint read is corrupt."""
    import jax2onnx
    import onnx

    run = policies.resolve_run(source)
    config = policies.load_config(run)
    env_config = policies.load_env_config(run)
    saved, _, step = checkpoint.restore_params_step(run / "checkpoints", step, skipped)
    params = policies.seed_params(saved, seed_index)
    networks = policies.networks_for(
        config.ppo, env_config.num_actions, nets.image_shape(env_config)
    )
    _check_fits(params["policy"], networks, env_config)
    obs_size, num_actions = env_config.obs_size, env_config.num_actions
    # The cnn encoder's reshapes of the dynamic batch leave onnx_ir shape constants without a
    # value type, which it skips serializing with a warning line each (the model checks below)
    serde = logging.getLogger("onnx_ir.serde")
    level = serde.level
    serde.setLevel(logging.ERROR)
    if nets.is_recurrent(networks):
        size = networks.gru_size
        fn, inputs = _recurrent_step(networks, params), [(BATCH, obs_size), (BATCH, size)]
        names, outputs = [INPUT, HIDDEN_IN], [OUTPUT, HIDDEN_OUT]
        signature = (
            f"{INPUT} ({BATCH}, {obs_size}), {HIDDEN_IN} ({BATCH}, {size}) float32 -> {OUTPUT} "
            f"({BATCH}, {num_actions}), {HIDDEN_OUT} ({BATCH}, {size}); {HIDDEN_IN} zeros at "
            f"an episode's start, then the step before's {HIDDEN_OUT}"
        )
    else:
        fn, inputs = functools.partial(networks.logits, params), [(BATCH, obs_size)]
        names, outputs = [INPUT], [OUTPUT]
        signature = f"{INPUT} ({BATCH}, {obs_size}) float32 -> {OUTPUT} ({BATCH}, {num_actions})"
    try:
        model = jax2onnx.to_onnx(
            fn,
            inputs,
            model_name="uav_rl_policy",
            opset=OPSET,
            input_names=names,
            output_names=outputs,
        )
    finally:
        serde.setLevel(level)
    record = json.loads((run / "config.json").read_text())
    meta = {
        "observation_layout": observation_layout(env_config, config.ppo),
        "action_table": action_table(env_config),
        "provenance": {
            "source": source,
            "run_dir": str(run.resolve()),
            "step": step,
            "seed_index": seed_index,
            **network_record(config.ppo),
            "uav_rl": _version("uav_rl"),
            "jax2onnx": _version("jax2onnx"),
            "commit": commit(),
            "run_provenance": record.get("provenance", {}),
        },
    }
    onnx.helper.set_model_props(model, {k: json.dumps(v) for k, v in meta.items()})
    model.doc_string = (
        f"uav_rl policy network: {signature}; argmax of {OUTPUT} is the action. "
        "metadata_props: observation_layout, action_table, provenance (JSON)."
    )
    # jax2onnx writes its newest IR version; declare the least the opset needs (no newer features)
    model.ir_version = onnx.helper.find_min_ir_version_for(model.opset_import)
    onnx.checker.check_model(model)
    return model


def _recurrent_step(networks: nets.RecurrentNetworks, params: nets.Params) -> Callable:
    """`(obs (B, D), hidden (B, G)) -> (logits (B, A), next_hidden (B, G))`: one step of the
    policy network with memory, in the model's input and output order."""

    def step(x, h):
        h, logits = networks.logits_step(params, h, x)
        return logits, h

    return step


def _check_fits(params: nets.Params, networks: nets.Networks, env_config: EnvConfig) -> None:
    """ValueError naming the first params leaf whose shape is not the one the run's networks
    take on its env (`env_config`'s observation, image and actions)."""
    key = jax.random.PRNGKey(0)
    want = jax.eval_shape(lambda k: networks.init(k, env_config.obs_size), key)["policy"]
    have = jax.tree_util.tree_flatten_with_path(params)[0]
    wanted = dict(jax.tree_util.tree_flatten_with_path(want)[0])
    if [p for p, _ in have] != list(wanted):
        raise ValueError(
            f"the params' layers {[jax.tree_util.keystr(p) for p, _ in have]} are not the "
            f"run's network's {[jax.tree_util.keystr(p) for p in wanted]}"
        )
    for path, leaf in have:
        if tuple(leaf.shape) != tuple(wanted[path].shape):
            raise ValueError(
                f"the params' {jax.tree_util.keystr(path)} is {tuple(leaf.shape)}; the run's "
                f"env config ({env_config.obs_size} observations, a {env_config.image_rows}x"
                f"{env_config.image_cols} image, {env_config.num_actions} actions) needs "
                f"{tuple(wanted[path].shape)}"
            )


def network_record(ppo: PPOConfig) -> dict[str, Any]:
    """What the provenance says of the network: its hidden sizes and encoder (with the conv
    layers of a cnn encoder), and where it has memory, the GRU's size and how to carry its
    hidden state."""
    out: dict[str, Any] = {"hidden_sizes": list(ppo.hidden_sizes), "encoder": ppo.encoder}
    if ppo.encoder == "cnn":
        out.update(
            cnn_channels=list(ppo.cnn_channels),
            cnn_kernels=list(ppo.cnn_kernels),
            cnn_strides=list(ppo.cnn_strides),
        )
    if ppo.memory != "none":
        out["memory"] = {
            "kind": ppo.memory,
            "hidden_size": ppo.gru_size,
            "input": HIDDEN_IN,
            "output": HIDDEN_OUT,
            "reset": f"{HIDDEN_IN} zeros at an episode's start; then each step's {HIDDEN_OUT}",
        }
    return out


def onnx_meta(model) -> dict[str, str]:
    """{key: value} of an ONNX model's metadata_props (values JSON for the keys above)."""
    return {p.key: p.value for p in model.metadata_props}


def parse(argv: list[str]) -> Args:
    """Args from the command line; exits 2 with one line on a bad flag, run, seed or step."""
    args = parse_or_exit(
        PROG,
        lambda: tyro.cli(
            Args, args=argv, prog=PROG, description=description(Args), registry=registry()
        ),
        argv,
        flags_of(Args),
    )
    if args.run is None:
        fail(PROG, f"RUN is required: {missing_run()}")
    check_output(PROG, args.out)
    check_run(PROG, args.run, seed_index=args.seed_index, step=args.step)
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else list(argv))
    try:
        extras.require("export", "writing ONNX", "jax2onnx", "onnx")
    except extras.MissingExtra as e:
        fail(PROG, str(e))
    try:
        model = export_model(args.run, args.seed_index, args.step, warn_skipped(PROG))
    except ValueError as e:
        fail(PROG, f"RUN: {e}")
    files.write_atomic(args.out, model.SerializeToString())
    meta = {k: json.loads(v) for k, v in onnx_meta(model).items()}
    print(
        f"wrote {args.out}: {INPUT} ({BATCH}, {meta['observation_layout']['size']}) -> "
        f"{OUTPUT} ({BATCH}, {len(meta['action_table'])}), step {meta['provenance']['step']}, "
        f"seed index {args.seed_index}"
    )


if __name__ == "__main__":
    main()
