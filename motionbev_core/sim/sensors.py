"""LiDAR sensor models of the simulator: beam layouts, firing times and the measurement model.

Spinning sensors (``hdl64``, ``vlp16``, ``vlp32``, ``os1-64``, ``os1-128``) turn clockwise seen from
above, starting and ending behind the vehicle (azimuth +pi); they face +x half-way
through the 0.1 s sweep, which is the scan's stamp (as KITTI, whose cameras fire then).
``livox-avia`` traces a non-repetitive rosette, the sum of two counter-rotating prisms, in
a 70.4 x 77.2 deg forward field of view. Firing times are seconds relative to the stamp.

The presets are ideal instruments. ``perturbed`` draws one real unit of a model: mounting
height and tilt, per-beam elevation / azimuth errors (the sensor reports its nominal angles,
so its points are slightly off), per-beam range bias, more or less range noise and dropout,
mixed pixels at depth edges and its own intensity gain.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from motionbev_core.errors import ConfigError

SWEEP_PERIOD_S = 0.1

# VLP-32C laser elevations (deg), from its user manual.
_VLP32C_ELEVATIONS = (
    -25.0, -15.639, -11.31, -8.843, -7.254, -6.148, -5.333, -4.667, -4.0, -3.667, -3.333,
    -3.0, -2.667, -2.333, -2.0, -1.667, -1.333, -1.0, -0.667, -0.333, 0.0, 0.333, 0.667,
    1.0, 1.333, 1.667, 2.333, 3.333, 4.667, 7.0, 10.333, 15.0,
)


@dataclass(frozen=True)
class SensorModel:
    """One LiDAR: geometry of its rays and how it measures them.

    Spinning sensors set ``elevations_deg`` and ``columns`` (firings per revolution);
    the rosette sets ``fov_deg`` (horizontal, vertical), ``points_per_sweep`` and ``lasers``.
    """

    name: str
    mount_height: float            # m, sensor origin above the ground under the vehicle
    max_range: float               # m; no return beyond
    min_range: float               # m; no return nearer
    range_sigma: float             # m, Gaussian range noise
    dropout: float                 # base probability that a return is lost
    elevations_deg: tuple[float, ...] = ()
    columns: int = 0
    fov_deg: tuple[float, float] = (0.0, 0.0)
    points_per_sweep: int = 0
    lasers: int = 1
    tilt_deg: tuple[float, float] = (0.0, 0.0)   # mounting roll, pitch relative to the body
    elevation_error_deg: tuple[float, ...] = ()  # per beam: true minus nominal
    azimuth_error_deg: tuple[float, ...] = ()
    range_bias: tuple[float, ...] = ()           # per beam, m
    mixed_pixel: float = 0.0    # probability that a return next to a depth edge is mixed
    intensity_gain: float = 1.0

    @property
    def spinning(self) -> bool:
        return self.columns > 0

    @property
    def rays_per_sweep(self) -> int:
        return len(self.elevations_deg) * self.columns if self.spinning else self.points_per_sweep


SENSORS: dict[str, SensorModel] = {
    s.name: s
    for s in (
        SensorModel(
            "hdl64", mount_height=1.73, max_range=100.0, min_range=1.0, range_sigma=0.02,
            dropout=0.05, columns=2083,
            elevations_deg=tuple(np.r_[np.linspace(2.0, -8.33, 32),
                                       np.linspace(-8.83, -24.8, 32)].tolist()),
        ),
        SensorModel(
            "vlp16", mount_height=1.8, max_range=100.0, min_range=0.8, range_sigma=0.015,
            dropout=0.06, columns=1800, elevations_deg=tuple(np.arange(-15.0, 16.0, 2.0).tolist()),
        ),
        SensorModel(
            "vlp32", mount_height=1.8, max_range=200.0, min_range=1.0, range_sigma=0.015,
            dropout=0.06, columns=1800, elevations_deg=_VLP32C_ELEVATIONS,
        ),
        SensorModel(
            "os1-64", mount_height=1.8, max_range=120.0, min_range=0.5, range_sigma=0.015,
            dropout=0.08, columns=1024,
            elevations_deg=tuple(np.linspace(22.5, -22.5, 64).tolist()),
        ),
        SensorModel(
            "os1-128", mount_height=1.8, max_range=120.0, min_range=0.5, range_sigma=0.015,
            dropout=0.08, columns=1024,
            elevations_deg=tuple(np.linspace(22.5, -22.5, 128).tolist()),
        ),
        SensorModel(
            "livox-avia", mount_height=1.6, max_range=190.0, min_range=1.0, range_sigma=0.02,
            dropout=0.05, fov_deg=(70.4, 77.2), points_per_sweep=24000, lasers=6,
        ),
    )
}


def get_sensor(name: str) -> SensorModel:
    """The sensor model called ``name``; ConfigError naming the known ones otherwise."""
    try:
        return SENSORS[name]
    except KeyError:
        raise ConfigError(f"unknown sensor {name!r}; known: {', '.join(SENSORS)}") from None


def perturbed(sensor: SensorModel, rng: np.random.Generator) -> SensorModel:
    """One unit of ``sensor`` as mounted on one vehicle (see the module docstring)."""
    beams = len(sensor.elevations_deg) if sensor.spinning else sensor.lasers
    return replace(
        sensor,
        mount_height=float(np.clip(sensor.mount_height + rng.uniform(-0.3, 0.3), 1.2, 2.3)),
        tilt_deg=tuple(np.clip(rng.normal(0.0, 0.8, 2), -2.5, 2.5).tolist()),
        elevation_error_deg=tuple(rng.normal(0.0, 0.06, beams).tolist()),
        azimuth_error_deg=tuple(rng.normal(0.0, 0.12, beams).tolist()),
        range_bias=tuple(rng.normal(0.0, 0.012, beams).tolist()),
        range_sigma=sensor.range_sigma * float(rng.uniform(0.8, 2.0)),
        dropout=float(min(sensor.dropout * rng.uniform(0.5, 2.5), 0.3)),
        mixed_pixel=float(rng.uniform(0.1, 0.6)),
        intensity_gain=float(rng.uniform(0.6, 1.4)),
    )


def mount_matrix(sensor: SensorModel) -> np.ndarray:
    """T_body_sensor's rotation (roll, then pitch) as a 4x4, no translation."""
    roll, pitch = np.deg2rad(sensor.tilt_deg)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    m = np.eye(4)
    m[:3, :3] = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) @ np.array(
        [[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return m


def angle_error(sensor: SensorModel) -> float:
    """Largest beam angle error (rad)."""
    errors = np.abs(np.r_[sensor.elevation_error_deg, sensor.azimuth_error_deg, 0.0])
    return float(np.deg2rad(errors.max()))


@dataclass
class RayFan:
    """One sweep's rays in the sensor frame, laid out [rows, columns].

    Columns are sorted by strictly decreasing azimuth and all rays of a column fire at
    the same time. Spinning sensors have one row per beam (decreasing elevation); the
    rosette has a single row whose rays all differ, so ``elevation`` is None.
    """

    dirs: np.ndarray              # float32 [R, C, 3] unit directions
    time: np.ndarray              # float64 [C] firing time, s relative to the stamp
    azimuth: np.ndarray           # float64 [C] strictly decreasing, in (-pi, pi]
    elevation: np.ndarray | None  # float64 [R] decreasing, or None
    ring: np.ndarray              # uint16 [R, C]: beam (0 = lowest) or rosette laser
    nominal: np.ndarray | None = None  # float32 [R, C, 3]: directions the sensor reports
                                       # (None: the true ones)

    @property
    def reported(self) -> np.ndarray:
        return self.dirs if self.nominal is None else self.nominal


def _directions(azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
    """Unit vectors [..., 3] (float32) for broadcastable azimuth / elevation arrays."""
    ce, se = np.cos(elevation), np.sin(elevation)
    out = np.empty(np.broadcast_shapes(np.shape(azimuth), np.shape(elevation)) + (3,),
                   np.float32)
    out[..., 0] = ce * np.cos(azimuth)
    out[..., 1] = ce * np.sin(azimuth)
    out[..., 2] = se
    return out


def sweep_rays(sensor: SensorModel, stamp_s: float, rng: np.random.Generator) -> RayFan:
    """The rays of the sweep stamped ``stamp_s`` (the rosette pattern depends on it).

    A spinning head's azimuths start at a random phase within one column step each
    sweep, since real sensors are not locked to the same azimuths every revolution.
    """
    if sensor.spinning:
        return _spinning_rays(sensor, rng.random())
    return _rosette_rays(sensor, stamp_s)


def _spinning_rays(sensor: SensorModel, phase: float) -> RayFan:
    cols = sensor.columns
    frac = (np.arange(cols) + phase) / cols
    azimuth = np.pi - 2.0 * np.pi * frac
    time = (frac - 0.5) * SWEEP_PERIOD_S
    order = np.argsort(sensor.elevations_deg)[::-1]
    elevation = np.deg2rad(np.asarray(sensor.elevations_deg, dtype=np.float64))[order]
    dirs = _directions(azimuth[None, :], elevation[:, None])
    ring = np.arange(len(elevation) - 1, -1, -1, dtype=np.uint16)
    ring = np.broadcast_to(ring[:, None], dirs.shape[:2])
    if not sensor.elevation_error_deg:
        return RayFan(dirs, time, azimuth, elevation, ring)
    d_el = np.deg2rad(np.asarray(sensor.elevation_error_deg))[order]
    d_az = np.deg2rad(np.asarray(sensor.azimuth_error_deg))[order]
    true = _directions(azimuth[None, :] + d_az[:, None], (elevation + d_el)[:, None])
    return RayFan(true, time, azimuth, elevation, ring, nominal=dirs)


# Rotation rates (Hz) of the two prisms; incommensurate, so the pattern never repeats.
_PRISM_HZ = (163.1, -97.3)


def _rosette_rays(sensor: SensorModel, stamp_s: float) -> RayFan:
    n, lasers = sensor.points_per_sweep, sensor.lasers
    k = np.arange(n)
    time = ((k + 0.5) / n - 0.5) * SWEEP_PERIOD_S
    laser = k % lasers
    t_abs = stamp_s + time
    phase = 2.0 * np.pi * laser / lasers
    a1 = 2.0 * np.pi * _PRISM_HZ[0] * t_abs + phase
    a2 = 2.0 * np.pi * _PRISM_HZ[1] * t_abs - 0.5 * phase
    # Each laser's pattern is shifted by a small fixed offset inside the unit disk.
    offset = 0.04 * np.stack([np.cos(phase), np.sin(phase)], axis=-1)
    u = 0.48 * (np.cos(a1) + np.cos(a2)) + offset[:, 0]
    v = 0.48 * (np.sin(a1) + np.sin(a2)) + offset[:, 1]
    half_h, half_v = np.deg2rad(sensor.fov_deg[0]) / 2.0, np.deg2rad(sensor.fov_deg[1]) / 2.0
    azimuth, elevation = u * half_h, v * half_v
    order = np.argsort(-azimuth, kind="stable")
    azimuth = azimuth[order]
    # Nudge ties apart so the azimuths decrease strictly.
    azimuth = azimuth - np.arange(n) * 1e-12
    dirs = _directions(azimuth, elevation[order])[None]
    return RayFan(dirs, time[order], azimuth, None, laser[order].astype(np.uint16)[None])


def intensity(reflectivity: np.ndarray, cos_incidence: np.ndarray,
              rng: np.random.Generator, gain: float = 1.0) -> np.ndarray:
    """Return intensity in [0, 1], quantised to 0.01 like KITTI.

    gain * reflectivity * (0.55 + 0.45 cos): calibrated sensors depend on incidence less than
    a Lambertian surface would; times log-normal speckle (sigma 0.12).
    """
    raw = gain * reflectivity * (0.55 + 0.45 * np.abs(cos_incidence))
    raw = raw * np.exp(rng.normal(0.0, 0.12, raw.shape))
    return (np.round(np.clip(raw, 0.0, 1.0) * 100.0) / 100.0).astype(np.float32)


def returns(sensor: SensorModel, rng_m: np.ndarray, strength: np.ndarray,
            rng: np.random.Generator) -> np.ndarray:
    """Bool mask of rays that give a point: within range and not dropped.

    A return is lost with probability ``dropout``, plus a range falloff
    ``(r / max_range)^4 * (1.2 - strength)`` so weak far returns vanish first.
    """
    in_range = (rng_m >= sensor.min_range) & (rng_m <= sensor.max_range)
    falloff = (rng_m / sensor.max_range) ** 4 * (1.2 - strength)
    p_loss = sensor.dropout + (1.0 - sensor.dropout) * np.clip(falloff, 0.0, 1.0)
    return in_range & (rng.random(rng_m.shape) >= p_loss)
