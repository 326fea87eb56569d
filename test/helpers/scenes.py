"""A tiny ray-cast street for tests: ground, two walls and one box driving past a moving sensor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbev_core.scan import Scan


@dataclass
class SceneFrame:
    scan: Scan
    on_box: np.ndarray  # bool [N]: the point hit the moving box


def _yaw_pose(x: float, y: float, yaw: float) -> np.ndarray:
    pose = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:2, 3] = [x, y]
    return pose


def _box_hits(origin: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Slab test: ray parameter of the first hit of an axis-aligned box (inf where missed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origin) / dirs
        t2 = (hi - origin) / dirs
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((tmax >= tmin) & (tmin > 0), tmin, np.inf)


def street(frames: int = 12, beams: int = 32, azimuths: int = 720, box_speed: float = 1.0,
           ego_speed: float = 0.5, period_ns: int = 100_000_000, start_ns: int = 10**18,
           ) -> list[SceneFrame]:
    """Scans in the sensor frame (sensor 1.73 m above ground) with world poses."""
    elev = np.deg2rad(np.linspace(2.0, -24.8, beams))
    azim = np.linspace(-np.pi, np.pi, azimuths, endpoint=False)
    el, az = np.meshgrid(elev, azim, indexing="ij")
    dirs_s = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    dirs_s = dirs_s.reshape(-1, 3)
    out = []
    for k in range(frames):
        pose = _yaw_pose(ego_speed * k, 0.0, 0.01 * k)
        pose[2, 3] = 1.73
        origin = pose[:3, 3]
        dirs = dirs_s @ pose[:3, :3].T
        with np.errstate(divide="ignore", invalid="ignore"):
            t_ground = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
            t_wall1 = np.where(dirs[:, 1] > 0, (8.0 - origin[1]) / dirs[:, 1], np.inf)
            t_wall2 = np.where(dirs[:, 1] < 0, (-9.0 - origin[1]) / dirs[:, 1], np.inf)
        bx = 25.0 - box_speed * k
        t_box = _box_hits(origin, dirs, np.array([bx, 2.0, 0.0]), np.array([bx + 4.0, 4.0, 1.6]))
        t_all = np.stack([t_ground, t_wall1, t_wall2, t_box], axis=1)
        t = t_all.min(axis=1)
        hit = np.isfinite(t) & (t < 70.0)
        world = origin + dirs[hit] * t[hit, None]
        local = (world - origin) @ pose[:3, :3]
        on_box = t_all[hit].argmin(axis=1) == 3
        scan = Scan(xyz=local.astype(np.float32), stamp_ns=start_ns + k * period_ns,
                    frame_id="lidar", intensity=np.full(len(local), 0.5, np.float32), pose=pose)
        out.append(SceneFrame(scan, on_box))
    return out
