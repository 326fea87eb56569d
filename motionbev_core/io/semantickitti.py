"""SemanticKITTI-layout I/O: read sequences, map labels to MOS classes, write predictions.

A sequence folder (``.../sequences/08``) holds::

    velodyne/NNNNNN.bin    float32 x, y, z, intensity
    labels/NNNNNN.label    uint32 (optional): semantic = lower 16 bits, instance = upper 16
    poses.txt              one 3x4 row-major T_world_cam0 per scan (camera frame)
    calib.txt              ``KEY: numbers`` lines; ``Tr`` = T_cam0_velo (3x4)
    times.txt              seconds, one per scan (optional; missing or not strictly increasing:
                           a warning, and the nominal 0.1 s spacing instead)

Poses are returned in the LiDAR frame relative to the first scan,
``T_i = inv(Tr) @ inv(P_0) @ P_i @ Tr`` (what the MotionBEV authors' generator uses).
"""

from __future__ import annotations

import shutil
import warnings
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionbev_core.errors import DatasetError, OutputError, PoseError
from motionbev_core.io.paths import check_writable, hidden_temp_path
from motionbev_core.scan import LABEL_MOVING, LABEL_STATIC, LABEL_UNKNOWN, Scan, check_pose

UNLABELED = 0
OUTLIER = 1
STATIC_RAW_IDS = (9, 10, 11, 13, 15, 16, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 52,
                  60, 70, 71, 72, 80, 81, 99)
MOVING_RAW_IDS = tuple(range(251, 260))
RAW_STATIC = 9
RAW_MOVING = 251

MOS_IGNORE = 0
MOS_STATIC = 1
MOS_MOVING = 2

DEFAULT_SCAN_PERIOD_S = 0.1

_INVALID = 255
_MOS_LUT = np.full(1 << 16, _INVALID, dtype=np.uint8)
_MOS_LUT[[UNLABELED, OUTLIER]] = MOS_IGNORE
_MOS_LUT[list(STATIC_RAW_IDS)] = MOS_STATIC
_MOS_LUT[list(MOVING_RAW_IDS)] = MOS_MOVING

_LABEL_FROM_MOS = np.array([LABEL_UNKNOWN, LABEL_STATIC, LABEL_MOVING], dtype=np.uint8)


def mos_classes(raw: np.ndarray, where: str = "labels") -> np.ndarray:
    """Map raw SemanticKITTI labels to MOS classes: 0 ignore, 1 static, 2 moving (uint8).

    Follows ``learning_map`` of semantic-kitti-api ``config/semantic-kitti-mos.yaml``:
    raw 0 (unlabeled) and 1 (outlier) -> 0, the static classes 9..99 -> 1, 251..259 -> 2.
    The instance id in the upper 16 bits is dropped. A raw id outside the SemanticKITTI
    label set raises DatasetError (``where`` names the source in the message).
    """
    arr = np.asarray(raw)
    if not np.issubdtype(arr.dtype, np.integer):
        raise DatasetError(f"{where}: labels must be integers, got {arr.dtype}")
    mos = _MOS_LUT[arr.reshape(-1).astype(np.uint32) & 0xFFFF]
    bad = mos == _INVALID
    if bad.any():
        ids = np.unique(arr.reshape(-1)[bad].astype(np.uint32) & 0xFFFF)
        raise DatasetError(
            f"{where}: {int(bad.sum())} points have raw semantic ids outside SemanticKITTI: "
            f"{ids[:10].tolist()}"
        )
    return mos


def mos_to_label(mos: np.ndarray) -> np.ndarray:
    """MOS classes (0 ignore, 1 static, 2 moving) -> our labels (255 unknown, 0, 1)."""
    return _LABEL_FROM_MOS[np.asarray(mos, dtype=np.uint8)]


# ---------------------------------------------------------------- file readers


def read_points(path: Path) -> np.ndarray:
    """Read a ``velodyne/*.bin`` file as float32 [N, 4] (x, y, z, intensity)."""
    path = Path(path)
    data = np.fromfile(path, dtype=np.float32)
    if data.size % 4:
        raise DatasetError(f"{path}: size {data.size * 4} bytes is not a multiple of 16")
    return data.reshape(-1, 4)


def read_labels(path: Path, n_points: int | None = None) -> np.ndarray:
    """Read a ``*.label`` file as uint32 [N]; check it has ``n_points`` entries if given."""
    path = Path(path)
    if path.stat().st_size % 4:
        raise DatasetError(f"{path}: size {path.stat().st_size} bytes is not a multiple of 4")
    labels = np.fromfile(path, dtype=np.uint32)
    if n_points is not None and len(labels) != n_points:
        raise DatasetError(f"{path}: {len(labels)} labels for {n_points} points")
    return labels


def _numbers(path: Path, line_no: int, text: str, count: int) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError as exc:
        raise DatasetError(f"{path}:{line_no}: not a list of numbers: {text!r}") from exc
    if len(values) != count:
        raise DatasetError(f"{path}:{line_no}: expected {count} numbers, got {len(values)}")
    return values


def _lines(path: Path) -> list[str]:
    """Lines of a text file, trailing blank lines removed."""
    lines = path.read_text().splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def _to_4x4(values: np.ndarray) -> np.ndarray:
    mat = np.eye(4)
    mat[:3, :4] = values.reshape(3, 4)
    return mat


def read_poses_file(path: Path) -> np.ndarray:
    """Read a KITTI ``poses.txt``: float64 [K, 4, 4], each line a rigid 3x4 row-major pose."""
    path = Path(path)
    poses = []
    for line_no, text in enumerate(_lines(path), start=1):
        pose = _to_4x4(_numbers(path, line_no, text, 12))
        try:
            poses.append(check_pose(pose))
        except PoseError as exc:
            raise DatasetError(f"{path}:{line_no}: {exc}") from exc
    return np.array(poses, dtype=np.float64).reshape(-1, 4, 4)


def read_calib_tr(path: Path) -> np.ndarray:
    """Read ``Tr`` (T_cam0_velo) from a KITTI ``calib.txt`` as a float64 4x4."""
    path = Path(path)
    tr = None
    for line_no, text in enumerate(_lines(path), start=1):
        key, sep, rest = text.partition(":")
        if not sep or not key.strip():
            raise DatasetError(f"{path}:{line_no}: expected 'KEY: numbers', got {text!r}")
        if key.strip() == "Tr":
            tr = _to_4x4(_numbers(path, line_no, rest, 12))
            try:
                tr = check_pose(tr)
            except PoseError as exc:
                raise DatasetError(f"{path}:{line_no}: Tr: {exc}") from exc
    if tr is None:
        raise DatasetError(f"{path}: no 'Tr:' line (T_cam0_velo)")
    return tr


def read_times_file(path: Path) -> np.ndarray:
    """Read a KITTI ``times.txt`` (seconds, one per line) as float64 [K]."""
    path = Path(path)
    lines = _lines(path)
    return np.array([_numbers(path, i, t, 1)[0] for i, t in enumerate(lines, start=1)])


def lidar_poses(cam_poses: np.ndarray, tr: np.ndarray) -> np.ndarray:
    """Camera-frame poses P_i -> LiDAR poses relative to scan 0: inv(Tr) inv(P_0) P_i Tr."""
    left = np.linalg.inv(tr) @ np.linalg.inv(cam_poses[0])
    return left @ cam_poses @ tr


def camera_poses(poses: np.ndarray, tr: np.ndarray) -> np.ndarray:
    """LiDAR poses T_i -> camera-frame poses P_i = Tr T_i inv(Tr) (inverse of lidar_poses)."""
    return tr @ poses @ np.linalg.inv(tr)


def _scan_files(velodyne: Path) -> list[Path]:
    files = list(velodyne.glob("*.bin"))
    bad = [f.name for f in files if not f.stem.isdigit()]
    if bad:
        raise DatasetError(f"{velodyne}: scan file names must be numbers, got {bad[:5]}")
    return sorted(files, key=lambda f: (int(f.stem), f.name))


# ---------------------------------------------------------------- sequences


@dataclass
class KittiFrame:
    """One scan of a sequence; ``index`` is its position, ``name`` its file stem."""

    index: int
    name: str
    points: np.ndarray
    labels: np.ndarray | None
    pose: np.ndarray
    stamp_ns: int

    def to_scan(self) -> Scan:
        """The scan as the pipeline's Scan (frame ``velodyne``, with intensity and pose)."""
        return Scan(
            xyz=self.points[:, :3],
            stamp_ns=self.stamp_ns,
            frame_id="velodyne",
            intensity=self.points[:, 3],
            pose=self.pose,
        )


class KittiSequence:
    """A SemanticKITTI sequence folder; validated at construction, frames read lazily."""

    def __init__(self, seq_dir: Path | str) -> None:
        self.seq_dir = Path(seq_dir)
        velodyne = self.seq_dir / "velodyne"
        if not velodyne.is_dir():
            raise DatasetError(f"{self.seq_dir}: no velodyne/ folder")
        self._scan_files = _scan_files(velodyne)
        n = len(self._scan_files)
        if n == 0:
            raise DatasetError(f"{velodyne}: no .bin scans")
        for path in self._scan_files:
            if path.stat().st_size % 16:
                raise DatasetError(f"{path}: size {path.stat().st_size} is not a multiple of 16")

        self._label_files = self._find_labels()
        self.tr = read_calib_tr(self._require("calib.txt"))
        cam_poses = read_poses_file(self._require("poses.txt"))
        if len(cam_poses) != n:
            path = self.seq_dir / "poses.txt"
            raise DatasetError(f"{path}: {len(cam_poses)} poses for {n} scans")
        self.poses = lidar_poses(cam_poses, self.tr)
        self.stamps_ns, self.stamps_from_file = self._read_stamps(n)

    def _require(self, name: str) -> Path:
        path = self.seq_dir / name
        if not path.is_file():
            raise DatasetError(f"{self.seq_dir}: missing {name}")
        return path

    def _find_labels(self) -> list[Path] | None:
        folder = self.seq_dir / "labels"
        if not folder.is_dir():
            return None
        files = [folder / f"{p.stem}.label" for p in self._scan_files]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise DatasetError(f"{folder}: no label file for {len(missing)} scans: {missing[:5]}")
        for scan, label in zip(self._scan_files, files, strict=True):
            if label.stat().st_size * 4 != scan.stat().st_size:
                raise DatasetError(
                    f"{label}: {label.stat().st_size // 4} labels for "
                    f"{scan.stat().st_size // 16} points in {scan.name}"
                )
        return files

    def _read_stamps(self, n: int) -> tuple[np.ndarray, bool]:
        path = self.seq_dir / "times.txt"
        if not path.is_file():
            warnings.warn(
                f"{self.seq_dir}: no times.txt, assuming {DEFAULT_SCAN_PERIOD_S} s between scans",
                stacklevel=3,
            )
            stamps = np.arange(n, dtype=np.int64) * int(DEFAULT_SCAN_PERIOD_S * 1e9)
            return stamps, False
        times = read_times_file(path)
        if len(times) != n:
            raise DatasetError(f"{path}: {len(times)} stamps for {n} scans")
        stamps = np.round(times * 1e9).astype(np.int64)
        bad = np.flatnonzero(np.diff(stamps) <= 0)
        if len(bad):  # every such step would restart the motion window
            k = int(bad[0]) + 1
            warnings.warn(
                f"{path}: stamps do not increase ({len(bad)} times, first at scan {k}: "
                f"{times[k - 1]:g} s then {times[k]:g} s); ignoring times.txt and assuming "
                f"{DEFAULT_SCAN_PERIOD_S} s between scans", stacklevel=3)
            return np.arange(n, dtype=np.int64) * int(DEFAULT_SCAN_PERIOD_S * 1e9), False
        return stamps, True

    @property
    def name(self) -> str:
        return self.seq_dir.name

    @property
    def has_labels(self) -> bool:
        return self._label_files is not None

    def frame_ids(self) -> list[str]:
        """File stems of the scans in sequence order (``'000000'``, ...)."""
        return [p.stem for p in self._scan_files]

    def __len__(self) -> int:
        return len(self._scan_files)

    def frame(self, i: int) -> KittiFrame:
        """Read scan ``i`` (and its labels, if the sequence has them)."""
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} out of range for {len(self)} scans")
        points = read_points(self._scan_files[i])
        labels = None
        if self._label_files is not None:
            labels = read_labels(self._label_files[i], len(points))
        return KittiFrame(
            index=i,
            name=self._scan_files[i].stem,
            points=points,
            labels=labels,
            pose=self.poses[i],
            stamp_ns=int(self.stamps_ns[i]),
        )

    def __iter__(self) -> Iterator[KittiFrame]:
        return (self.frame(i) for i in range(len(self)))


# ---------------------------------------------------------------- writers


def _frame_name(frame: int | str) -> str:
    name = f"{frame:06d}" if isinstance(frame, int) else str(frame)
    if not name.isdigit():
        raise DatasetError(f"frame name must be a number, got {name!r}")
    return name


def predictions_dir(pred_root: Path | str, seq_name: str) -> Path:
    """Benchmark layout: ``pred_root/sequences/<seq>/predictions``."""
    return Path(pred_root) / "sequences" / seq_name / "predictions"


@contextmanager
def prediction_folder(pred_root: Path | str, seq_name: str,
                      overwrite: bool = False) -> Iterator[Path]:
    """A temporary predictions root for one sequence, moved into place when the block ends well.

    Afterwards ``predictions_dir(pred_root, seq_name)`` holds exactly this run's files; when
    the block raises (Ctrl-C and SIGTERM included) nothing new is left. Existing predictions
    are refused unless ``overwrite``, and even then only a folder of ``.label`` files is
    replaced.
    """
    final = predictions_dir(pred_root, seq_name)
    if final.exists() or final.is_symlink():
        if not overwrite:
            raise OutputError(f"{final} already holds predictions; pass --force to replace them")
        if final.is_symlink() or not final.is_dir() or any(
                not p.is_file() or p.suffix != ".label" for p in final.iterdir()):
            raise OutputError(f"{final} holds more than .label files; --force replaces only a "
                              "folder of predictions")
    existing = next(p for p in (final.parent, *final.parent.parents) if p.exists())
    check_writable(existing)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = hidden_temp_path(final.parent, "predictions")
    done = False
    try:
        tmp.mkdir()
        yield tmp
        written = predictions_dir(tmp, seq_name)
        written.mkdir(parents=True, exist_ok=True)
        if final.exists():
            shutil.rmtree(final)
        written.rename(final)
        done = True
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if not done:  # the folders this run created, when they stayed empty
            for folder in (final.parent, *final.parent.parents):
                if folder == existing:
                    break
                try:
                    folder.rmdir()
                except OSError:
                    break


def write_predictions(
    pred_root: Path | str, seq_name: str, frame: int | str, label: np.ndarray
) -> Path:
    """Write our labels (0 static, 1 moving, 255 unknown) as a benchmark ``.label`` file.

    Static -> 9, moving -> 251, unknown -> 0 (uint32). ``frame`` is the scan's file stem
    or its number (zero-padded to 6 digits). Returns the written path.
    """
    label = np.asarray(label)
    valid = (label == LABEL_STATIC) | (label == LABEL_MOVING) | (label == LABEL_UNKNOWN)
    if label.ndim != 1 or not valid.all():
        raise DatasetError("prediction labels must be a 1-D array of 0 / 1 / 255")
    raw = np.select([label == LABEL_STATIC, label == LABEL_MOVING], [RAW_STATIC, RAW_MOVING], 0)
    folder = predictions_dir(pred_root, seq_name)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{_frame_name(frame)}.label"
    raw.astype(np.uint32).tofile(path)
    return path


def read_prediction_file(path: Path) -> np.ndarray:
    """Read a benchmark prediction file as our labels: raw 0/1 -> 255, static -> 0, moving -> 1."""
    return mos_to_label(mos_classes(read_labels(path), where=str(path)))


def read_predictions(pred_root: Path | str, seq_name: str, frame: int | str) -> np.ndarray:
    """Read what write_predictions wrote, as uint8 0 static / 1 moving / 255 unknown."""
    path = predictions_dir(pred_root, seq_name) / f"{_frame_name(frame)}.label"
    if not path.is_file():
        raise DatasetError(f"missing prediction file {path}")
    return read_prediction_file(path)


def write_poses_file(path: Path, cam_poses: np.ndarray) -> None:
    """Write a KITTI ``poses.txt`` (camera-frame poses [K, 4, 4], full float64 precision)."""
    _write_matrices(path, cam_poses)


def _write_matrices(path: Path, mats: np.ndarray, keys: Sequence[str] | None = None) -> None:
    rows = [" ".join(f"{v:.17g}" for v in m[:3, :4].reshape(-1)) for m in mats]
    if keys is not None:
        rows = [f"{k}: {r}" for k, r in zip(keys, rows, strict=True)]
    path.write_text("".join(r + "\n" for r in rows))


def write_sequence(
    out_dir: Path | str,
    frames: Iterable[tuple[np.ndarray, np.ndarray | None, np.ndarray]],
    times: Sequence[float] | np.ndarray,
    tr: np.ndarray | None = None,
) -> Path:
    """Write scans as a SemanticKITTI sequence folder that KittiSequence reads back.

    ``frames`` yields ``(points, labels, pose)`` per scan: points float [N, 4] (x, y, z,
    intensity) or [N, 3] (intensity 0); labels uint32 raw SemanticKITTI [N] (semantic |
    instance << 16) or None for every frame; pose T_world_lidar 4x4 in any world frame.
    ``times`` are seconds per scan; ``tr`` is T_cam0_velo (identity if None).

    Writes ``velodyne/``, ``labels/`` (if labelled), ``poses.txt`` (camera frame,
    P_i = Tr T_i inv(Tr)), ``calib.txt`` (P0..P3 = [I | 0] placeholders, Tr) and
    ``times.txt``. Reading back gives poses relative to the first: inv(T_0) T_i.
    ``out_dir`` must not already hold scans. Returns ``out_dir``.
    """
    out = Path(out_dir)
    velodyne, label_dir = out / "velodyne", out / "labels"
    if velodyne.is_dir() and any(velodyne.iterdir()):
        raise DatasetError(f"{velodyne}: already holds scans; write into an empty folder")
    tr = np.eye(4) if tr is None else np.asarray(tr, dtype=np.float64)
    if tr.shape == (3, 4):
        tr = _to_4x4(tr)
    try:
        tr = check_pose(tr)
    except PoseError as exc:
        raise DatasetError(f"Tr: {exc}") from exc
    velodyne.mkdir(parents=True, exist_ok=True)

    poses, labelled = [], None
    for i, (points, labels, pose) in enumerate(frames):
        if labelled is None:
            labelled = labels is not None
        elif labelled != (labels is not None):
            raise DatasetError(f"frame {i}: labels must be given for every frame or for none")
        try:
            poses.append(check_pose(pose))
        except PoseError as exc:
            raise DatasetError(f"frame {i}: {exc}") from exc
        _write_frame(velodyne, label_dir, i, points, labels)
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    if not poses or len(times) != len(poses):
        raise DatasetError(f"{len(times)} times for {len(poses)} frames (need one per frame)")

    _write_matrices(out / "poses.txt", camera_poses(np.array(poses), tr))
    placeholder = _to_4x4(np.eye(3, 4).reshape(-1))
    _write_matrices(out / "calib.txt", np.array([placeholder] * 4 + [tr]),
                    keys=("P0", "P1", "P2", "P3", "Tr"))
    (out / "times.txt").write_text("".join(f"{t:.9f}\n" for t in times))
    return out


def _write_frame(
    velodyne: Path, label_dir: Path, i: int, points: np.ndarray, labels: np.ndarray | None
) -> None:
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise DatasetError(f"frame {i}: points must have shape [N, 3] or [N, 4], got {pts.shape}")
    if pts.shape[1] == 3:
        pts = np.hstack([pts, np.zeros((len(pts), 1), dtype=np.float32)])
    pts.tofile(velodyne / f"{i:06d}.bin")
    if labels is None:
        return
    lab = np.asarray(labels)
    if lab.shape != (len(pts),) or not np.issubdtype(lab.dtype, np.integer):
        raise DatasetError(
            f"frame {i}: labels must be integers of shape ({len(pts)},), "
            f"got {lab.dtype} {lab.shape}"
        )
    if lab.size and (lab.min() < 0 or lab.max() > np.iinfo(np.uint32).max):
        raise DatasetError(f"frame {i}: labels must fit in uint32")
    label_dir.mkdir(exist_ok=True)
    lab.astype(np.uint32).tofile(label_dir / f"{i:06d}.label")
