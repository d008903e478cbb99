"""The simulator as a ROS 2 participant: the env flown by velocity commands from DDS.

Episode i resets from the first key of `split(fold_in(key(seed), i))`, as
`evaluation.run_episodes` draws its episode i, so the sim with `seed=EVAL_KEY` flies the test
set that `python -m uav_rl.evaluate` flies. Per episode the sim publishes the obstacles (a new
world replaces the last), the goal and an episode-start event; then per control step the clock,
/tf, the odometry and (unless the step ended the episode) the depth image, and at the end an
episode-end event with the outcome. Simulation time runs on across episodes, one control period
per step and one between episodes, from `control_dt_s` (it never repeats a stamp).

Each step flies the newest `geometry_msgs/Twist` on `/uav/cmd_vel` (`command.step_command`,
clipped to the vehicle's limits):
- real time (`rate_hz`): a step every 1 / rate_hz s of wall time (10 Hz: the env's own
  period), from the first command on (until one comes it waits, re-sending the first
  observation every second); no command for `command_timeout_s` -> hover (0, 0), said once.
- lock-step (`rate_hz=None`): each step waits for the answer to the observation it published:
  a Twist whose DDS source timestamp is that observation's stamp (the pilot writes its answers
  so); other commands are ignored. While it waits it re-sends the observation every second
  (a pilot that joined late gets it). It waits for the first answer of the run without limit and
  for later ones `command_timeout_s`, then gives up (`NoCommand`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any, TextIO

import jax
import numpy as np
from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.util import duration

from uav_rl import task
from uav_rl.env import Env, State
from uav_rl.ros2 import command, convert, transport
from uav_rl.ros2 import messages as m

RESEND_S = 1.0
"""Lock-step: the sim re-sends the observation it waits on this often (s)."""
LOCKSTEP_TIMEOUT_S = 10.0
"""Lock-step's default command timeout (s) after the first answer."""


class NoCommand(RuntimeError):
    """Lock-step: no answer to an observation within the timeout."""


def outcome(info: dict[str, Any]) -> str:
    """The report name (`task.OUTCOMES`: goal, collision, timeout, nonfinite) of the step that
    ended an episode."""
    return next(name for name, flag in task.OUTCOMES.items() if info[flag] > 0)


def episode_event(kind: str, episode: int, stamp_ns: int, info: dict[str, Any]) -> dict:
    """The JSON object of an episode event: kind "start" (with start, goal, world_id) or "end"
    (with outcome, steps, return, path_length); both with the episode index and the stamp (s)."""
    event = {"event": kind, "episode": episode, "stamp_s": stamp_ns / 1e9}
    if kind == "start":
        event.update(
            start=[float(x) for x in info["start"]],
            goal=[float(x) for x in info["goal"]],
            world_id=int(info["world"].id),
        )
    else:
        event.update(
            outcome=outcome(info),
            steps=int(info["steps"]),
            **{"return": float(info["return"])},
            path_length=float(info["path_length"]),
        )
    return event


class Sim:
    """The env, its compiled steps and the bridge's writers and command reader on `bus`."""

    def __init__(self, env: Env, bus: transport.Bus, log: Callable[[str], Any] = print):
        self.env, self.bus, self.log = env, bus, log
        self.reset, self.step, self.depth_m = command.compiled(env)
        self.table = command.action_table(env.config)
        self.period_ns = round(env.config.control_dt_s * 1e9)
        names = (m.DEPTH, m.ODOM, m.GOAL, m.EPISODE, m.OBSTACLES, m.TF, m.TF_STATIC, m.CLOCK)
        self.writers = {name: bus.writer(name) for name in names}
        self.commands = bus.reader(m.CMD_VEL, transport.COMMAND_READER)
        self.waitset = WaitSet(bus.participant)
        self.waitset.attach(
            ReadCondition(self.commands, SampleState.Any | ViewState.Any | InstanceState.Any)
        )
        self.tick = 1  # sim time = tick * control period; a DDS source timestamp of 0 is avoided
        self.latest: tuple[np.float32, np.float32, float] | None = None  # forward, yaw, wall s
        self.hovering = False
        self.answered = False

    @property
    def now_ns(self) -> int:
        return self.tick * self.period_ns

    def warm_up(self, key: jax.Array) -> None:
        """Compile reset, step and depth before anything is published, so that a pilot never
        waits on a compile."""
        state = self.reset(jax.random.split(key)[0])
        f, y = self.table[0]
        nxt = self.step(state, f, y, np.int32(0))
        jax.block_until_ready(self.depth_m(nxt.data.qpos, nxt.info))

    def publish_observation(self, state: State, depth: bool = True) -> None:
        qpos, qvel = jax.device_get((state.data.qpos, state.data.qvel))
        ns = self.now_ns
        w = self.writers
        w[m.CLOCK].write(m.Clock(convert.stamp(ns)))
        w[m.TF].write(convert.transforms(qpos, ns))
        w[m.ODOM].write(convert.odometry(qpos, qvel, ns))
        if depth:  # odometry first: the pilot acts on a depth image once it has its odometry
            image = np.asarray(self.depth_m(state.data.qpos, state.info))
            w[m.DEPTH].write(convert.depth_image(image, ns))

    def start_episode(self, key: jax.Array, episode: int, publish_world: bool) -> State:
        state = self.reset(key)
        info = jax.device_get(state.info)
        ns = self.now_ns
        if publish_world:
            layout = self.env.worlds.layout(info["world"])
            self.writers[m.OBSTACLES].write(convert.obstacle_markers(layout, ns))
        self.writers[m.GOAL].write(convert.goal_pose(info["goal"], ns))
        self.event(episode_event("start", episode, ns, info))
        self.publish_observation(state)
        return state

    def event(self, event: dict) -> None:
        self.writers[m.EPISODE].write(m.String(json.dumps(event)))

    def _take_commands(self) -> list:
        return transport.take_all(self.commands)

    def command_realtime(self, timeout_s: float) -> tuple[np.float32, np.float32]:
        """The newest command, or hover where none came for `timeout_s`."""
        now = time.monotonic()
        for s in self._take_commands():
            self.latest = (*command.clip_command(self.env.config, s.linear.x, s.angular.z), now)
        if self.latest is None or now - self.latest[2] > timeout_s:
            if not self.hovering:
                self.log(f"sim: no velocity command on {m.CMD_VEL} for {timeout_s:g} s: hovering")
                self.hovering = True
            return np.float32(0.0), np.float32(0.0)
        if self.hovering:
            self.log(f"sim: velocity commands on {m.CMD_VEL} again")
            self.hovering = False
        return self.latest[0], self.latest[1]

    def command_lockstep(self, state: State, timeout_s: float) -> tuple[np.float32, np.float32]:
        """The answer to the observation published at `now_ns`: waits for it, re-sending the
        observation every `RESEND_S`; NoCommand after `timeout_s` (none for the first)."""
        stamp = self.now_ns
        return self._wait(state, lambda s: s.sample_info.source_timestamp == stamp, timeout_s)

    def first_command(self, state: State) -> None:
        """Real time: waits, without limit, for any first command before the clock starts."""
        self.latest = (*self._wait(state, lambda s: True, None), time.monotonic())

    def _wait(self, state: State, accept, timeout_s: float | None) -> tuple[np.float32, np.float32]:
        start = time.monotonic()
        resend = start + RESEND_S
        if not self.answered:
            self.log(f"sim: waiting for a pilot on {m.CMD_VEL}")
        while True:
            for s in self._take_commands():
                if accept(s):
                    self.answered = True
                    return command.clip_command(self.env.config, s.linear.x, s.angular.z)
            now = time.monotonic()
            if self.answered and timeout_s is not None and now - start > timeout_s:
                raise NoCommand(
                    f"no answer on {m.CMD_VEL} to the observation at t={self.now_ns / 1e9:.1f} s "
                    f"within {timeout_s:g} s (lock-step); is the pilot running?"
                )
            if now > resend:
                self.publish_observation(state)
                resend = now + RESEND_S
            self.waitset.wait(duration(milliseconds=50))

    def run(
        self,
        key: jax.Array,
        episodes: int,
        rate_hz: float | None,
        command_timeout_s: float | None = None,
        out: TextIO | None = None,
        ends: list[dict] | None = None,
    ) -> list[dict]:
        """Flies `episodes` episodes from `key` (real time at `rate_hz` steps per second, or
        lock-step where None). Returns their end events, appended to `ends` where given (what
        an interrupted run flew) and written to `out` as JSON lines, each as its episode
        ends."""
        lockstep = rate_hz is None
        if command_timeout_s is None:
            command_timeout_s = LOCKSTEP_TIMEOUT_S if lockstep else 3 * self.env.config.control_dt_s
        self.writers[m.TF_STATIC].write(convert.camera_transform(self.env.config.camera_offset_m))
        sampled = self.env.config.world.fixed_layout is None
        period_s = None if lockstep else 1.0 / rate_hz
        ends = [] if ends is None else ends
        next_t = time.monotonic()
        for i in range(episodes):
            reset_key, _ = jax.random.split(jax.random.fold_in(key, i))  # evaluation's episode i
            state = self.start_episode(reset_key, i, publish_world=sampled or i == 0)
            if not lockstep and not self.answered:
                self.first_command(state)
                next_t = time.monotonic()
            while True:
                if lockstep:
                    forward, yaw = self.command_lockstep(state, command_timeout_s)
                else:
                    next_t += period_s
                    pause = next_t - time.monotonic()
                    if pause > 0:
                        time.sleep(pause)
                    else:
                        next_t = time.monotonic()  # behind: no burst to catch up
                    forward, yaw = self.command_realtime(command_timeout_s)
                state = self.step(state, forward, yaw, command.action_of(self.table, forward, yaw))
                self.tick += 1
                done = bool(state.done)
                self.publish_observation(state, depth=not done)
                if done:
                    break
            end = episode_event("end", i, self.now_ns, jax.device_get(state.info))
            self.event(end)
            ends.append(end)
            self.log(
                f"sim: episode {i}: {end['outcome']} after {end['steps']} steps, "
                f"return {end['return']:.1f}"
            )
            if out is not None:
                out.write(json.dumps(end) + "\n")
                out.flush()
            self.tick += 1  # the gap between two episodes: no stamp repeats
        return ends


def summary(ends: list[dict]) -> str:
    """One line: the number of episodes and of each outcome."""
    counts = {name: sum(e["outcome"] == name for e in ends) for name in task.OUTCOMES}
    rate = counts["goal"] / len(ends) if ends else 0.0
    parts = ", ".join(f"{k} {v}" for k, v in counts.items())
    return f"{len(ends)} episodes: {parts} (goal rate {rate:.0%})"
