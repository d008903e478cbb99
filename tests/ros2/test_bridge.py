"""The bridge over DDS: the loopback-only participant, the sim's and the pilot's protocol, and
sim and pilot in separate processes flying the same episodes as in-process evaluation.

Every participant here uses `transport.connect` on a random high domain id: loopback only."""

import json
import random
import re
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET

import jax
import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from uav_rl import evaluation  # noqa: E402
from uav_rl.config import EnvConfig  # noqa: E402
from uav_rl.ros2 import cli, convert, pilot, sim, transport  # noqa: E402
from uav_rl.ros2 import messages as m  # noqa: E402
from uav_rl.runs import policies  # noqa: E402

_USED: set[int] = set()


def domain_id() -> int:
    """A fresh random high domain id (a domain's config is fixed once per process)."""
    while (d := random.randrange(150, 230)) in _USED:
        pass
    _USED.add(d)
    return d


def wait_for(predicate, timeout_s: float = 5.0, poll=None):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if poll is not None:
            poll()
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError("timed out")


NS = {"c": "https://cdds.io/config"}


def test_loopback_config_keeps_everything_on_127_0_0_1():
    root = ET.fromstring(transport.loopback_config())
    (iface,) = root.findall("c:Domain/c:General/c:Interfaces/c:NetworkInterface", NS)
    assert iface.get("address") == "127.0.0.1" and iface.get("multicast") == "false"
    assert root.find("c:Domain/c:General/c:AllowMulticast", NS).text == "false"
    peers = root.findall("c:Domain/c:Discovery/c:Peers/c:Peer", NS)
    assert [p.get("address") for p in peers] == ["127.0.0.1"]
    assert root.find("c:Domain/c:Discovery/c:ParticipantIndex", NS).text == "auto"
    assert root.find("c:Domain", NS).get("Id") == "any"


def test_participant_runs_the_loopback_config_not_cyclonedds_uri(tmp_path, monkeypatch, capsys):
    """Cyclone's own trace of the configuration it runs: interface lo only, multicast off, the
    one peer 127.0.0.1; a CYCLONEDDS_URI in the environment is not read."""
    theirs = tmp_path / "theirs.log"
    user = f"<CycloneDDS><Domain><Tracing><Verbosity>config</Verbosity><OutputFile>{theirs}</OutputFile></Tracing></Domain></CycloneDDS>"  # noqa: E501
    monkeypatch.setenv("CYCLONEDDS_URI", user)
    trace = tmp_path / "ours.log"
    bus = transport.connect(domain_id(), trace_file=str(trace), prog="test")
    assert "test: ignoring CYCLONEDDS_URI" in capsys.readouterr().err
    text = wait_for(
        lambda: trace.exists() and "selected interfaces" in trace.read_text() and trace.read_text()
    )
    assert re.search(r"selected interfaces: lo \(index \d+[^)]*\)\s*$", text, re.M), text
    assert re.search(r"General/AllowMulticast/#text: false", text)
    peers = re.findall(r"Discovery/Peers/Peer\[@Address\]: (\S+)", text)
    assert peers == ["127.0.0.1"]
    assert not theirs.exists()
    del bus


def test_domain_id_is_checked():
    with pytest.raises(ValueError, match=r"an int in \[0, 232\]; got 233"):
        transport.connect(233)


@pytest.fixture(scope="module")
def bus():
    return transport.connect(domain_id())


def test_pilot_hovers_on_missing_and_stale_inputs_and_says_so(bus):
    cfg = EnvConfig()
    brain = pilot.Brain(lambda obs, key: 12, cfg)  # (2 m/s, 0 rad/s) whatever it sees
    lines: list[str] = []
    p = pilot.Pilot(brain, bus, stale_after_s=0.3, log=lines.append)
    w = {name: bus.writer(name) for name in (m.DEPTH, m.ODOM, m.GOAL)}
    cmds = bus.reader(m.CMD_VEL, transport.COMMAND_READER)
    got: list = []

    def commands():
        got.extend(transport.take_all(cmds))
        return got

    for _ in range(4):
        p.poll(0.05)
    assert lines == ["pilot: no depth on /uav/depth yet: hovering"]
    hover = wait_for(commands)
    assert all(c.linear.x == 0 and c.angular.z == 0 for c in hover)

    def publish(ns, rows=cfg.image_rows, cols=cfg.image_cols):
        w[m.ODOM].write(convert.odometry(np.array([0, 0, 1.5, 1, 0, 0, 0.0]), np.zeros(6), ns))
        w[m.DEPTH].write(convert.depth_image(np.full((rows, cols), 5.0), ns))

    def answer_to(ns):
        return next((c for c in got if c.sample_info.source_timestamp == ns), None)

    w[m.GOAL].write(convert.goal_pose(np.array([5.0, 0.0, 1.5]), 100_000_000))
    publish(100_000_000)
    cmd = wait_for(lambda: commands() and answer_to(100_000_000), poll=lambda: p.poll(0.05))
    assert (cmd.linear.x, cmd.angular.z) == (2.0, 0.0)
    assert lines[-1] == "pilot: flying"

    time.sleep(0.4)  # nothing new: stale
    got.clear()
    p.poll(0.05)
    assert re.fullmatch(
        r"pilot: depth on /uav/depth stale \(nothing new for \d+\.\d s\): hovering", lines[-1]
    )
    stale = wait_for(commands)
    assert all(c.linear.x == 0 and c.angular.z == 0 for c in stale)

    publish(200_000_000)
    wait_for(lambda: commands() and answer_to(200_000_000), poll=lambda: p.poll(0.05))
    assert lines[-1] == "pilot: inputs fresh again: flying"

    publish(300_000_000, rows=3, cols=4)
    wait_for(lambda: lines[-1].startswith("pilot: depth image is 3x4"), poll=lambda: p.poll(0.05))
    assert lines[-1] == "pilot: depth image is 3x4; the policy sees 9x12: hovering"

    p.exit_on_stale = True
    time.sleep(0.4)
    with pytest.raises(pilot.Stale, match="stale"):
        p.poll(0.05)


def test_sim_publishes_an_episode_and_waits_for_the_answer_to_it(env, bus):
    """Lock-step: only a command stamped with the observation's stamp answers it."""
    readers = {n: bus.reader(n) for n in (m.DEPTH, m.ODOM, m.GOAL, m.OBSTACLES, m.EPISODE, m.CLOCK)}
    lines: list[str] = []
    s = sim.Sim(env, bus, log=lines.append)
    cmd = bus.writer(m.CMD_VEL)
    state = s.start_episode(jax.random.PRNGKey(0), 0, publish_world=True)
    got = {n: wait_for(lambda r=r: transport.take_all(r)) for n, r in readers.items()}
    (event,) = [json.loads(e.data) for e in got[m.EPISODE]]
    assert event["event"] == "start" and event["episode"] == 0
    np.testing.assert_allclose(event["goal"], np.asarray(state.info["goal"]))
    np.testing.assert_array_equal(
        convert.read_goal(got[m.GOAL][-1]), np.asarray(state.info["goal"])
    )
    assert got[m.DEPTH][-1].header.stamp.to_ns() == s.now_ns == got[m.CLOCK][-1].clock.to_ns()
    layout = env.worlds.layout(None)
    assert len(got[m.OBSTACLES][-1].markers) == 2 + layout.num_obstacles

    result = {}
    thread = threading.Thread(target=lambda: result.update(cmd=s.command_lockstep(state, 5.0)))
    thread.start()
    cmd.write(convert.twist(1.0, 0.5))  # no stamp: not an answer
    time.sleep(0.2)
    assert thread.is_alive()
    cmd.write(convert.twist(3.0, -0.25), timestamp=s.now_ns)  # clipped to 2 m/s
    thread.join(5.0)
    assert result["cmd"] == (np.float32(2.0), np.float32(-0.25))
    with pytest.raises(sim.NoCommand, match=r"no answer on /uav/cmd_vel .* within 0.3 s"):
        s.command_lockstep(state, 0.3)

    assert s.command_realtime(0.3) == (0.0, 0.0)  # nothing new for 0.3 s: hover
    assert lines[-1] == "sim: no velocity command on /uav/cmd_vel for 0.3 s: hovering"
    # real time starts its clock on the first command of any stamp
    thread = threading.Thread(target=lambda: s.first_command(state))
    thread.start()
    time.sleep(0.1)
    assert thread.is_alive()
    cmd.write(convert.twist(1.0, 0.5))
    thread.join(5.0)
    assert not thread.is_alive()
    assert s.command_realtime(0.3) == (np.float32(1.0), np.float32(0.5))
    assert lines[-1] == "sim: velocity commands on /uav/cmd_vel again"


EPISODES = 2


def test_sim_and_pilot_processes_fly_the_evaluation_episodes(tmp_path, cache_env):
    """`python -m uav_rl.ros2 sim --as-fast-as-possible` and `... pilot pretrained:fast` in two
    processes over DDS reach the outcomes, step counts and returns of
    `evaluation.run_episodes` on the same episodes (key(EVAL_KEY), the test split)."""
    d, out = str(domain_id()), tmp_path / "episodes.jsonl"
    base = [sys.executable, "-m", "uav_rl.ros2"]
    env_vars = {**cache_env, "JAX_PLATFORMS": "cpu"}
    env_vars.pop("CYCLONEDDS_URI", None)
    run = dict(env=env_vars, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    flags = ["--episodes", str(EPISODES), "--as-fast-as-possible", "--out", str(out)]
    simp = subprocess.Popen([*base, "sim", "--domain-id", d, *flags], **run)
    pilotp = subprocess.Popen([*base, "pilot", "pretrained:fast", "--domain-id", d], **run)
    try:
        env = policies.make_env_for("pretrained:fast", split="test")
        src = policies.policy_source("pretrained:fast", env)
        key = jax.random.key(evaluation.EVAL_KEY)
        eps = evaluation.run_episodes(env, src.act, key, EPISODES, **src.episode_kwargs)
        sim_out, _ = simp.communicate(timeout=300)
    finally:
        pilotp.terminate()
        pilot_out, _ = pilotp.communicate(timeout=60)
        simp.kill()
    assert simp.returncode == 0, sim_out
    assert pilotp.returncode == 0, pilot_out
    assert "pilot: flying" in pilot_out
    ends = [json.loads(line) for line in out.read_text().splitlines()]
    assert [e["episode"] for e in ends] == list(range(EPISODES))
    assert [e["outcome"] for e in ends] == [
        evaluation.outcome_name(eps, i) for i in range(EPISODES)
    ]
    assert [e["steps"] for e in ends] == eps["length"].tolist()
    np.testing.assert_allclose([e["return"] for e in ends], eps["return"], rtol=1e-6)
    np.testing.assert_allclose([e["path_length"] for e in ends], eps["path_length"], rtol=1e-6)
    assert f"{EPISODES} episodes: goal" in sim_out


def test_cli_errors_are_one_line(capsys):
    cases = [
        (["sim", "--rate-hz", "5", "--as-fast-as-possible"], "give --rate-hz R"),
        (["sim", "--domain-id", "500"], "--domain-id must be an int in [0, 232]; got 500"),
        (["sim", "--episodes", "0"], "--episodes must be an int >= 1; got 0"),
        (["sim", "--rate-hz", "-1"], "--rate-hz must be a number > 0"),
        (["fly"], "the command must be one of sim, pilot, dds-config; got 'fly'"),
        (["pilot"], "give RUN:"),
        (["pilot", "pretrained:nope"], "unknown pretrained policy 'pretrained:nope'"),
        (
            ["pilot", "pretrained:fast", "--stale-after-s", "0"],
            "--stale-after-s must be a number > 0",
        ),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2, argv
        assert err.count("\n") == 1 and err.startswith("python -m uav_rl.ros2"), err
        assert message in err, err


def test_dds_config_prints_the_loopback_xml(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["dds-config"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == transport.loopback_config()
