"""Kinematics of the simulated world: speed profiles, planar paths and their combination.

Lengths in metres, times in seconds, angles in radians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

FAR = 3000.0  # paths extend this far beyond their defined pieces


@dataclass(frozen=True)
class SpeedProfile:
    """Speed piecewise linear between knots (constant outside); distance is its integral."""

    t: np.ndarray
    v: np.ndarray
    s0: float = 0.0  # distance at t[0]

    @classmethod
    def knots(cls, *pairs: tuple[float, float]) -> SpeedProfile:
        t, v = np.array(pairs, dtype=np.float64).T
        return cls(t, v)

    def anchored(self, t: float, s: float) -> SpeedProfile:
        """The same profile shifted so that ``distance(t) == s``."""
        return SpeedProfile(self.t, self.v, self.s0 + s - float(self.distance(np.array(t))))

    def speed(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self.t, self.v)

    def _segment(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        dt = np.diff(self.t)
        accel = np.diff(self.v) / dt
        inside = (t >= self.t[0]) & (t < self.t[-1])
        return k, np.where(inside, accel[k], 0.0), dt

    def accel(self, t: np.ndarray) -> np.ndarray:
        return self._segment(t)[1]

    def distance(self, t: np.ndarray) -> np.ndarray:
        k, accel, dt = self._segment(t)
        steps = 0.5 * (self.v[1:] + self.v[:-1]) * dt
        s_knots = self.s0 + np.concatenate([[0.0], np.cumsum(steps)])
        tau = t - self.t[k]
        inside = s_knots[k] + self.v[k] * tau + 0.5 * accel * tau * tau
        before = self.s0 + self.v[0] * (t - self.t[0])
        after = s_knots[-1] + self.v[-1] * (t - self.t[-1])
        return np.where(t < self.t[0], before, np.where(t >= self.t[-1], after, inside))


@dataclass(frozen=True)
class Path:
    """A planar curve by arc length: vertices, and the heading along it (unwrapped)."""

    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray

    @classmethod
    def build(cls, start: tuple[float, float], heading: float,
              pieces: Sequence[tuple[float, float]] = ()) -> Path:
        """From ``start``: pieces of (length, turn), straight when turn is 0, else an arc.

        The path continues straight for ``FAR`` before the start and after the last piece.
        """
        xy = [np.array(start, dtype=np.float64) - FAR * np.array([np.cos(heading),
                                                                   np.sin(heading)])]
        s, h = [-FAR], [heading]
        xy.append(np.array(start, dtype=np.float64))
        s.append(0.0)
        h.append(heading)
        for length, turn in [*pieces, (FAR, 0.0)]:
            steps = 1 if turn == 0 else max(2, int(np.ceil(length / 0.25)))
            for _ in range(steps):
                step, h0 = length / steps, h[-1]
                h1 = h0 + turn / steps
                if turn == 0:
                    delta = step * np.array([np.cos(h0), np.sin(h0)])
                else:
                    r = step / (h1 - h0)
                    delta = r * np.array([np.sin(h1) - np.sin(h0), np.cos(h0) - np.cos(h1)])
                xy.append(xy[-1] + delta)
                s.append(s[-1] + step)
                h.append(h1)
        return cls(np.array(s), np.array(xy), np.array(h))

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])],
                      axis=-1)
        return xy, np.interp(s, self.s, self.heading)


@dataclass(frozen=True)
class Motion:
    """Where a vehicle or person is: a path travelled with a speed profile."""

    path: Path
    profile: SpeedProfile

    def state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """xy [n, 2], yaw [n], speed [n], acceleration [n] at times ``t`` [n]."""
        t = np.asarray(t, dtype=np.float64)
        xy, yaw = self.path.at(self.profile.distance(t))
        return xy, yaw, self.profile.speed(t), self.profile.accel(t)


def stop_go(v: float, t_stop: float, wait: float, decel: float, accel: float,
            v_after: float) -> SpeedProfile:
    """Cruise at v, brake to stand still at ``t_stop``, wait, then accelerate to v_after."""
    t_go = t_stop + wait
    return SpeedProfile.knots((t_stop - v / decel - 1e3, v), (t_stop - v / decel, v),
                              (t_stop, 0.0), (t_go, 0.0), (t_go + v_after / accel, v_after),
                              (t_go + v_after / accel + 1e3, v_after))


def steady(v: float) -> SpeedProfile:
    """Constant speed ``v``."""
    return SpeedProfile.knots((-1e3, v), (1e3, v))
