"""The DDS side of the bridge: a participant kept on the loopback interface, and the QoS of
each topic.

`connect(domain_id)` creates the process's Cyclone DDS domain from `loopback_config()`, passed
to the domain in-process: every socket on 127.0.0.1, no multicast, discovery by unicast to
127.0.0.1 only, so nothing the bridge sends leaves the machine. A user's own `CYCLONEDDS_URI`
is used instead only where asked (`use_env_config=True`, the commands' `--use-env-dds-config`),
e.g. to reach another machine; otherwise it is ignored, with one line saying so.

QoS follows ROS 2's profiles so that `ros2 topic echo` and RViz match with their defaults:
writers are reliable (a reliable writer serves best-effort and reliable readers alike); the
goal, the obstacles and /tf_static are transient local with depth 1, so a late joiner gets them;
readers of streams are best effort with depth 1 (the newest sample is the one that counts).
"""

from __future__ import annotations

import os
import sys
import xml.etree.ElementTree as ET
from typing import Any, NamedTuple

from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from uav_rl.ros2 import messages

LOOPBACK = "127.0.0.1"
MAX_PARTICIPANTS = 32
"""Participants (processes) per domain on one machine: unicast discovery probes this many
ports of each peer (Cyclone's `MaxAutoParticipantIndex`)."""
DOMAIN_IDS = range(0, 233)
"""DDS domain ids whose ports (7400 + 250 * id + ...) fit in 16 bits; ROS 2 accepts the same."""


def loopback_config(trace_file: str | None = None) -> str:
    """Cyclone DDS XML that keeps a participant on the loopback interface: interface
    127.0.0.1, multicast off, the only discovery peer 127.0.0.1 (`ParticipantIndex` auto, so
    that peers find each other's ports by unicast). `trace_file`: also write Cyclone's trace of
    its effective configuration there (tests read it)."""
    root = ET.Element("CycloneDDS", xmlns="https://cdds.io/config")
    domain = ET.SubElement(root, "Domain", Id="any")
    general = ET.SubElement(domain, "General")
    interfaces = ET.SubElement(general, "Interfaces")
    ET.SubElement(interfaces, "NetworkInterface", address=LOOPBACK, multicast="false")
    ET.SubElement(general, "AllowMulticast").text = "false"
    discovery = ET.SubElement(domain, "Discovery")
    ET.SubElement(discovery, "ParticipantIndex").text = "auto"
    ET.SubElement(discovery, "MaxAutoParticipantIndex").text = str(MAX_PARTICIPANTS - 1)
    peers = ET.SubElement(discovery, "Peers")
    ET.SubElement(peers, "Peer", address=LOOPBACK)
    if trace_file is not None:
        tracing = ET.SubElement(domain, "Tracing")
        ET.SubElement(tracing, "Verbosity").text = "config"
        ET.SubElement(tracing, "OutputFile").text = trace_file
    return ET.tostring(root, encoding="unicode")


def check_domain_id(domain_id: int) -> int:
    """`domain_id` where it is a valid DDS domain id (`DOMAIN_IDS`); else ValueError."""
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or domain_id not in DOMAIN_IDS:
        raise ValueError(f"must be an int in [0, {DOMAIN_IDS.stop - 1}]; got {domain_id!r}")
    return domain_id


# QoS of the bridge's endpoints (ROS 2's default profile is reliable, volatile, keep last 10).
STREAM_WRITER = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(depth=10),
)
LATCHED_WRITER = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(depth=1),
)
STREAM_READER = Qos(
    Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(depth=1)
)
LATCHED_READER = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(depth=1),
)
COMMAND_READER = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(depth=10),
)
"""Velocity commands: reliable and deep enough that the sim sees every one (lock-step answers
are picked out by their source timestamp)."""

LATCHED_TOPICS = (messages.GOAL, messages.OBSTACLES, messages.TF_STATIC)


class Bus(NamedTuple):
    """A participant and its domain (kept alive together), with the bridge's topics."""

    domain: Domain | None
    participant: DomainParticipant
    topics: dict[str, Topic]

    def writer(self, ros_name: str) -> DataWriter:
        qos = LATCHED_WRITER if ros_name in LATCHED_TOPICS else STREAM_WRITER
        return DataWriter(self.participant, self.topics[ros_name], qos=qos)

    def reader(self, ros_name: str, qos: Qos | None = None) -> DataReader:
        if qos is None:
            qos = LATCHED_READER if ros_name in LATCHED_TOPICS else STREAM_READER
        return DataReader(self.participant, self.topics[ros_name], qos=qos)


_DOMAINS: dict[int, Domain] = {}


def connect(
    domain_id: int = 0,
    *,
    use_env_config: bool = False,
    trace_file: str | None = None,
    prog: str = "uav_rl.ros2",
) -> Bus:
    """A participant on DDS domain `domain_id` with every topic of `messages.TOPICS`: on the
    loopback interface only (`loopback_config`), unless `use_env_config`, where Cyclone reads
    the user's `CYCLONEDDS_URI` (or its built-in defaults, which use every interface). The
    loopback domain is created once per id and process (`trace_file` applies to that one)."""
    check_domain_id(domain_id)
    domain = None
    if not use_env_config:
        if os.environ.get("CYCLONEDDS_URI"):
            print(
                f"{prog}: ignoring CYCLONEDDS_URI (loopback only; --use-env-dds-config uses it)",
                file=sys.stderr,
            )
        domain = _DOMAINS.get(domain_id)
        if domain is None:  # one per id and process; later participants join it
            domain = _DOMAINS[domain_id] = Domain(domain_id, loopback_config(trace_file))
    participant = DomainParticipant(domain_id)
    topics = {
        name: Topic(participant, messages.dds_topic(name), msg_type)
        for name, msg_type in messages.TOPICS.items()
    }
    return Bus(domain, participant, topics)


def take_all(reader: DataReader) -> list[Any]:
    """Every valid sample `reader` holds, oldest first (each with its `sample_info`)."""
    out = []
    while True:
        batch = reader.take(N=64)
        if not batch:
            return out
        out.extend(s for s in batch if s.sample_info.valid_data)
