"""Time stamps: ROS time messages and (sec, nanosec) pairs to and from integer nanoseconds."""

from __future__ import annotations

from typing import Any

from motionbev_core.errors import CloudFormatError

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp: Any) -> int:
    """Nanoseconds of a ROS time: ROS 2 / rosbags ``sec``+``nanosec``, ROS 1 ``secs``+``nsecs``."""
    for sec_name, nsec_name in (("sec", "nanosec"), ("sec", "nsec"), ("secs", "nsecs")):
        if hasattr(stamp, sec_name) and hasattr(stamp, nsec_name):
            return int(getattr(stamp, sec_name)) * NS_PER_S + int(getattr(stamp, nsec_name))
    raise CloudFormatError(f"stamp {stamp!r} has neither sec/nanosec nor secs/nsecs")


def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a nanosecond stamp, nanosec in [0, 1e9)."""
    return divmod(int(stamp_ns), NS_PER_S)
