"""Environment that keeps every ROS 2 / Fast DDS socket on the loopback interface.

Tests and demos start each ROS process with :func:`loopback_env`: the Fast DDS profile
``config/fastdds_loopback.xml`` (one UDPv4 transport whitelisted to 127.0.0.1, unicast-only
discovery with 127.0.0.1 as initial peer), ``RMW_IMPLEMENTATION=rmw_fastrtps_cpp`` and a free
``ROS_DOMAIN_ID``.

``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set to ``SYSTEM_DEFAULT``, not ``LOCALHOST``: with
``LOCALHOST`` rmw_fastrtps (Jazzy) appends an any-address metatraffic locator to the profile's
list, and the participant then binds 0.0.0.0 and every external interface (measured with
``ss -uanp``). ``SYSTEM_DEFAULT`` leaves the profile in charge.

This module must not import rclpy: the core CLI uses it before starting a ROS process.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

PACKAGE = "motionbev_ros"
PROFILE_NAME = "fastdds_loopback.xml"
DOMAIN_MIN, DOMAIN_MAX = 1, 100
# Variables that would re-open discovery beyond the profile; loopback_env blanks them.
_BLANKED = ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER", "ROS_SUPER_CLIENT",
            "FASTDDS_BUILTIN_TRANSPORTS", "RMW_FASTRTPS_USE_QOS_FROM_XML")


def profile_path() -> Path:
    """The loopback profile: the source tree's ``config/`` or an install's share folder."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / "config" / PROFILE_NAME]
    candidates += [p / "share" / PACKAGE / "config" / PROFILE_NAME for p in here.parents]
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    candidates += [Path(p) / "share" / PACKAGE / "config" / PROFILE_NAME for p in prefixes if p]
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f"{PROFILE_NAME} not found next to {here} nor in an install share")


def _participant_ports(domain_id: int, participants: int = 4) -> Iterator[int]:
    """RTPS well-known unicast ports (PB 7400, DG 250, d1 10, d3 11, PG 2) of a domain."""
    base = 7400 + 250 * domain_id
    for pid in range(participants):
        yield base + 10 + 2 * pid
        yield base + 11 + 2 * pid


def domain_in_use(domain_id: int) -> bool:
    """True when a participant of ``domain_id`` already holds a loopback discovery port."""
    for port in _participant_ports(domain_id):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:
                return True
    return False


_next_offset = 0


def free_domain_id() -> int:
    """A domain id in 1..100 derived from the pid, skipping domains that are in use.

    Successive calls in one process return different ids, so each test gets its own.
    """
    global _next_offset
    span = DOMAIN_MAX - DOMAIN_MIN + 1
    for step in range(span):
        candidate = DOMAIN_MIN + (os.getpid() * 7 + _next_offset + step) % span
        if not domain_in_use(candidate):
            _next_offset += step + 1
            return candidate
    raise RuntimeError("every ROS domain id in 1..100 is in use on 127.0.0.1")


def loopback_env(domain_id: int | None = None, apply: bool = False) -> dict[str, str]:
    """Variables that confine ROS 2 traffic to 127.0.0.1; ``apply`` also sets them in os.environ.

    ``domain_id=None`` picks a free one with :func:`free_domain_id`. Merge the result over
    ``os.environ`` for a subprocess: ``env={**os.environ, **loopback_env()}``.
    """
    profile = str(profile_path())
    env = {
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "FASTRTPS_DEFAULT_PROFILES_FILE": profile,
        "FASTDDS_DEFAULT_PROFILES_FILE": profile,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
        "ROS_DOMAIN_ID": str(free_domain_id() if domain_id is None else int(domain_id)),
    }
    env.update(dict.fromkeys(_BLANKED, ""))
    if apply:
        os.environ.update(env)
    return env
