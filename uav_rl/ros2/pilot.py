"""A trained policy as a ROS 2 participant: depth, odometry and goal in, velocity commands out.

The pilot rebuilds the policy's observation from `/uav/depth` (sensor_msgs/Image),
`/uav/odom` (nav_msgs/Odometry) and `/uav/goal` (geometry_msgs/PoseStamped) with the env's own
functions (`command.observation`) and publishes the chosen action's forward speed and yaw rate
as a geometry_msgs/Twist on `/uav/cmd_vel`. Nothing in it is specific to this package's sim: a
ROS 2 system that publishes those topics (a real depth camera: 32FC1 m or 16UC1 mm, the policy's
image size) is flown the same way.

When it acts: on a depth image whose stamp is at least one control period after the last one
it answered (the camera may run faster than the policy), once it holds odometry stamped no
more than `sync_slop_s` before the image; the answer is written with the image's stamp as its
DDS source timestamp (what the lock-step sim waits for). An image it already answered is
answered again with the same command (a re-sent observation).

When it hovers: while an input is missing (none received yet), stale (nothing new for
`stale_after_s`, on the wall clock) or unusable (another image size or encoding), it publishes
a zero Twist every control period and says so in one line when that starts, and again when
fresh inputs let it fly on; with `exit_on_stale`, inputs that go stale after it has flown end
it instead (`Stale`). A new goal (another stamp) starts a new episode: the previous action an
observation may carry is cleared.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.util import duration

from uav_rl.config import EnvConfig
from uav_rl.ros2 import command, convert, transport
from uav_rl.ros2 import messages as m

INPUTS = {"depth": m.DEPTH, "odometry": m.ODOM, "goal": m.GOAL}
"""The pilot's inputs -> their topics. The goal is latched (one per episode), never stale."""


class Stale(RuntimeError):
    """`exit_on_stale`: the inputs went stale after the pilot had flown."""


class Brain:
    """The policy and its observation, with no DDS: what the pilot computes from messages."""

    def __init__(self, policy: Callable, cfg: EnvConfig):
        self.cfg = cfg
        self.table = command.action_table(cfg)
        self._observe = jax.jit(functools.partial(command.observation, cfg))
        self._policy = policy
        self._key = jax.random.PRNGKey(0)  # a deterministic policy ignores it

    def warm_up(self) -> None:
        rows, cols = self.cfg.image_rows, self.cfg.image_cols
        depth = np.full((rows, cols), self.cfg.max_range_m, np.float32)
        zero3 = np.zeros(3, np.float32)
        self.act(depth, zero3, np.array([1, 0, 0, 0], np.float32), zero3, -1)

    def act(self, depth_m, pos, quat_wxyz, goal, prev_action: int) -> int:
        """The policy's action () of one observation's parts."""
        obs = self._observe(depth_m, pos, quat_wxyz, goal, np.int32(prev_action))
        return int(self._policy(obs, self._key))


class Pilot:
    """The pilot's state between samples: the newest of each input (sample, wall time of
    receipt), the last answer, and whether it is hovering."""

    def __init__(
        self,
        brain: Brain,
        bus: transport.Bus,
        *,
        stale_after_s: float | None = None,
        sync_slop_s: float | None = None,
        exit_on_stale: bool = False,
        log: Callable[[str], Any] = print,
    ):
        cfg = brain.cfg
        self.brain, self.log = brain, log
        self.period_s = cfg.control_dt_s
        self.stale_after_s = stale_after_s if stale_after_s is not None else 3 * self.period_s
        self.sync_slop_ns = round(
            1e9 * (sync_slop_s if sync_slop_s is not None else self.period_s / 2)
        )
        self.exit_on_stale = exit_on_stale
        self.readers = {name: bus.reader(topic) for name, topic in INPUTS.items()}
        self.writer = bus.writer(m.CMD_VEL)
        self.waitset = WaitSet(bus.participant)
        mask = SampleState.Any | ViewState.Any | InstanceState.Any
        for r in self.readers.values():
            self.waitset.attach(ReadCondition(r, mask))
        self.latest: dict[str, tuple[Any, float]] = {}
        self.pending = False  # a depth image came that is not answered yet
        self.answered: tuple[int, int] | None = None  # (depth stamp ns, action)
        self.goal_stamp: int | None = None
        self.prev_action = -1
        self.problem: str | None = "starting"
        self.flown = False
        self.last_hover = -np.inf
        self.commands = 0  # answers published

    def poll(self, timeout_s: float) -> None:
        """Waits up to `timeout_s` for samples, then acts on what it holds."""
        self.waitset.wait(duration(seconds=timeout_s))
        now = time.monotonic()
        for name, reader in self.readers.items():
            samples = transport.take_all(reader)
            if samples:
                self.latest[name] = (samples[-1], now)
                self.pending |= name == "depth"
        self.tick(now)

    def check(self, now: float) -> str | None:
        """What keeps the pilot from flying now, in a few words, or None."""
        for name in INPUTS:
            if name not in self.latest:
                return f"no {name} on {INPUTS[name]} yet"
        for name in ("depth", "odometry"):
            age = now - self.latest[name][1]
            if age > self.stale_after_s:
                return f"{name} on {INPUTS[name]} stale (nothing new for {age:.1f} s)"
        img = self.latest["depth"][0]
        want = (self.brain.cfg.image_rows, self.brain.cfg.image_cols)
        if (img.height, img.width) != want:
            return f"depth image is {img.height}x{img.width}; the policy sees {want[0]}x{want[1]}"
        return None

    def tick(self, now: float) -> None:
        """Acts on the inputs held at wall time `now`, or hovers where they do not do."""
        problem = self.check(now)
        depth = None
        if problem is None:
            try:
                depth = convert.read_depth(self.latest["depth"][0], self.brain.cfg.max_range_m)
            except convert.BadInput as e:
                problem = str(e)
        if problem is not None:
            if problem.split(" (")[0] != (self.problem or "").split(" (")[0]:
                self.log(f"pilot: {problem}: hovering")
            self.problem = problem
            if self.exit_on_stale and self.flown:
                raise Stale(problem)
            if now - self.last_hover >= self.period_s:
                self.hover()
                self.last_hover = now
            return
        if self.problem is not None:
            self.log("pilot: inputs fresh again: flying" if self.flown else "pilot: flying")
            self.problem = None
        if self.pending:
            self.answer(depth)

    def answer(self, depth_m: np.ndarray) -> None:
        """Answers the newest depth image (once its odometry is in)."""
        img, odom, goal = (self.latest[k][0] for k in ("depth", "odometry", "goal"))
        img_ns, odom_ns = img.header.stamp.to_ns(), odom.header.stamp.to_ns()
        goal_ns = goal.header.stamp.to_ns()
        if goal_ns != self.goal_stamp:  # a new goal: a new episode
            self.goal_stamp, self.prev_action = goal_ns, -1
        last = self.answered
        if last is not None and img_ns == last[0]:  # a re-sent image: the same answer
            self.pending = False
            self._publish(*last)
            return
        if last is not None and last[0] < img_ns < last[0] + self.period_ns - 1_000_000:
            self.pending = False  # faster than the policy's control period: skip it
            return
        if odom_ns < img_ns - self.sync_slop_ns:
            return  # its odometry is not in yet
        self.pending = False
        pos, quat = convert.read_pose(odom)
        action = self.brain.act(depth_m, pos, quat, convert.read_goal(goal), self.prev_action)
        self.prev_action = action
        self.answered = (img_ns, action)
        self._publish(img_ns, action)
        self.flown = True

    @property
    def period_ns(self) -> int:
        return round(self.period_s * 1e9)

    def _publish(self, stamp_ns: int, action: int) -> None:
        forward, yaw = self.brain.table[action]
        self.writer.write(convert.twist(forward, yaw), timestamp=stamp_ns)
        self.commands += 1

    def hover(self) -> None:
        """One zero Twist (e.g. on the way out)."""
        self.writer.write(convert.twist(0.0, 0.0))
