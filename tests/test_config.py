"""EnvConfig validation: bad values raise ValueError naming the field and the allowed range."""

import dataclasses

import pytest

from uav_rl import EnvConfig
from uav_rl.layout import DEFAULT_LAYOUT, Box, Rect
from uav_rl.worlds import of_layout

BAD = [
    ({"split": "val"}, "split", "one of"),
    ({"goal_radius_m": 0.0}, "goal_radius_m", "> 0"),
    ({"goal_radius_m": -1.0}, "goal_radius_m", "> 0"),
    ({"max_range_m": float("nan")}, "max_range_m", "> 0"),
    ({"physics_dt_s": 0.02}, "physics_dt_s", "(0, 0.01]"),
    ({"control_dt_s": 0.105}, "control_dt_s", "whole multiple"),
    ({"image_rows": 0}, "image_rows", "int > 0"),
    ({"image_cols": 12.0}, "image_cols", "int > 0"),
    ({"max_episode_steps": -5}, "max_episode_steps", "int > 0"),
    ({"horizontal_fov_deg": 190.0}, "horizontal_fov_deg", "(0, 180)"),
    ({"quad_radius_m": 2.0}, "start_clearance_m", ">= quad_radius_m"),
    ({"forward_speeds_m_s": ()}, "forward_speeds_m_s", "non-empty"),
    ({"camera_offset_m": (0.1, 0.0)}, "camera_offset_m", "3 finite"),
    ({"substep_unroll": 0}, "substep_unroll", "int >= 1"),
]


@pytest.mark.parametrize(("kwargs", "field", "allowed"), BAD)
def test_bad_values_name_field(kwargs, field, allowed):
    with pytest.raises(ValueError, match=rf"EnvConfig\.{field} must be") as e:
        EnvConfig(**kwargs)
    assert allowed in str(e.value)


def test_start_rect_overlapping_obstacle():
    lay = dataclasses.replace(
        DEFAULT_LAYOUT, boxes=(*DEFAULT_LAYOUT.boxes, Box(-12.0, 0.0, 0.5, 0.5, 4.0))
    )
    with pytest.raises(ValueError, match=r"EnvConfig\.world\.layout\.train_rects must be clear"):
        EnvConfig(world=of_layout(lay))


def test_test_rect_overlapping_train_rect():
    lay = dataclasses.replace(
        DEFAULT_LAYOUT, test_rects=(*DEFAULT_LAYOUT.test_rects, Rect(-13.0, -12.0, -1.0, 1.0))
    )
    with pytest.raises(ValueError, match=r"EnvConfig\.world\.layout\.test_rects must be disjoint"):
        EnvConfig(world=of_layout(lay))


def test_small_arena_rejected():
    lay = dataclasses.replace(DEFAULT_LAYOUT, half_extent_m=8.0)
    with pytest.raises(ValueError, match=r"half_extent_m must be >= 10"):
        EnvConfig(world=of_layout(lay))


def test_defaults_and_derived():
    cfg = EnvConfig()
    assert cfg.substeps == 10 and cfg.num_actions == 15
    assert cfg.fovy_deg == pytest.approx(73.7398, abs=1e-3)
    assert cfg.world.layout.num_obstacles >= 10


def test_old_run_config_loads():
    """A config.json written before the layout moved into `world` and before `substep_unroll`
    was the env's (tests/data/old_run): its top-level layout is read into `world.layout`; the
    trainer's unroll of then is read into the env by `runs.files.read_config`."""
    import json
    import pathlib

    old = json.loads((pathlib.Path(__file__).parent / "data/old_run/config.json").read_text())
    assert "layout" in old["env"] and "substep_unroll" not in old["env"]
    cfg = EnvConfig.from_dict(old["env"])
    assert cfg.world.family == "random" and cfg.world.layout == DEFAULT_LAYOUT
    assert cfg.substep_unroll == 2
    assert "layout" not in cfg.to_dict() and "layout" in cfg.to_dict()["world"]
    from uav_rl.runs import files

    path = pathlib.Path(__file__).parent / "data/old_run/config.json"
    run = files.read_config(path)
    assert run.env == cfg.replace(substep_unroll=old["train"]["substep_unroll"])
    assert run.env.substep_unroll != 2  # the old run's was 1: read, not defaulted


def test_older_layout_form_reads_into_the_world():
    lay = dataclasses.replace(DEFAULT_LAYOUT, boxes=DEFAULT_LAYOUT.boxes[:3])
    cfg = EnvConfig(world=of_layout(lay), split="test")
    d = cfg.to_dict()
    d["layout"] = d["world"].pop("layout")
    assert EnvConfig.from_dict(d) == cfg
    assert EnvConfig.from_dict({"layout": d["layout"]}) == cfg.replace(split="train")
    d["layout"]["boxes"][0]["width_m"] = 1.0
    with pytest.raises(ValueError, match=r"EnvConfig\.layout\.boxes\.width_m must be a known"):
        EnvConfig.from_dict(d)
