"""Training data: labelled scans with motion channels, from SemanticKITTI-layout sequences.

Motion channels are computed on the fly, sequence by sequence, with the inference code
(``MotionWindow`` under the runtime config, window reset on time gaps like ``Segmenter``). They
are kept in memory, or, with a cache folder, written once as one ``.npz`` per scan under
``<cache>/<sequence>-<key>/`` where the key hashes the motion and grid config and the sequence's
files; ``meta.json`` is written last, so an interrupted sequence is recomputed. A sequence is not
cached when its disk lacks room for it (``CACHE_BYTES_PER_SCAN_BYTE`` x its scans' size, plus
``CACHE_RESERVE_BYTES``): the run stops with a ``DatasetError`` instead of filling the disk.
Scans are then served in any order (shuffled across sequences) by :class:`MosDataset`.

Non-finite points are dropped from training scans (the pipeline labels them unknown); their
number is counted per sequence.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import DatasetError
from motionbev_core.grid import PolarGrid
from motionbev_core.io.semantickitti import MOS_MOVING, MOS_STATIC, KittiSequence, mos_classes
from motionbev_core.motion import MotionWindow, is_time_jump
from motionbev_core.scan import finite_rows
from motionbev_core.sim.classes import ROAD_USER_GROUPS, RoadUserGroup, road_user_group
from motionbev_core.training.augment import sample_augment, sample_blank_mask, sample_intensity
from motionbev_core.training.config import AugmentConfig
from motionbev_core.training.targets import NUM_CLASSES, voxel_targets

CACHE_VERSION = 1


@dataclass
class FrameData:
    """One labelled scan with its motion channels (finite points only, in file order)."""

    points: np.ndarray   # float32 [M, 4]: x, y, z, intensity
    labels: np.ndarray   # uint32 [M]: raw SemanticKITTI labels
    motion: np.ndarray   # float32 [M, C]


@dataclass
class FrameRef:
    """A scan of the training / validation set, held in memory or in the cache."""

    sequence: str
    name: str
    data: FrameData | None = None
    path: Path | None = None

    def load(self) -> FrameData:
        if self.data is not None:
            return self.data
        if self.path is None:
            raise DatasetError(f"frame {self.name} has neither data nor a cache file")
        with np.load(self.path) as f:
            motion = np.zeros((len(f["points"]), int(f["channels"])), dtype=np.float32)
            motion[f["motion_rows"]] = f["motion_values"]
            return FrameData(f["points"], f["labels"], motion)


@dataclass
class SequenceSet:
    """The scans of one sequence, its voxel class counts and its dropped non-finite points."""

    seq_dir: Path
    frames: list[FrameRef]
    class_counts: np.ndarray   # int64 [2]: static, moving voxels (no augmentation)
    nonfinite_points: int = 0


def motion_frames(seq: KittiSequence,
                  runtime: MotionBEVConfig) -> Iterator[tuple[str, FrameData, int]]:
    """(name, scan with motion channels, non-finite points dropped) for every scan, in order."""
    if not seq.has_labels:
        raise DatasetError(f"{seq.seq_dir}: training needs labels/ (none found)")
    window = MotionWindow(runtime.motion, runtime.grid)
    last_stamp = None
    for frame in seq:
        if frame.labels is None:
            raise DatasetError(f"{seq.seq_dir}: scan {frame.name} has no label file")
        finite = finite_rows(frame.points[:, :3])
        points, labels = frame.points[finite], frame.labels[finite]
        jump = is_time_jump(last_stamp, frame.stamp_ns, runtime.motion.max_gap_s)
        outputs = window.reset() if jump else []
        last_stamp = frame.stamp_ns
        token = (frame.name, points, labels, int((~finite).sum()))
        outputs += window.push(points[:, :3], frame.pose, token=token)
        yield from _unpack(outputs)
    yield from _unpack(window.flush())


def _unpack(outputs: list) -> Iterator[tuple[str, FrameData, int]]:
    for out in outputs:
        name, points, labels, nonfinite = out.token
        yield name, FrameData(points, labels, out.channels), nonfinite


def frame_class_counts(data: FrameData, grid: PolarGrid) -> np.ndarray:
    """int64 [2]: static and moving voxels of a scan (in-grid points, majority vote)."""
    proj = grid.project(data.points[:, :3], data.points[:, 3])
    keep = proj.in_grid
    return voxel_targets(proj.voxel_key[keep], mos_classes(data.labels[keep])).class_counts()


def cache_folder(cache_dir: Path, seq: KittiSequence, runtime: MotionBEVConfig) -> Path:
    """``<cache>/<name>-<key>``; the key changes with the motion / grid config or the files."""
    def listing(sub: str, pattern: str) -> list[tuple[str, int]]:
        return [(p.name, p.stat().st_size) for p in sorted((seq.seq_dir / sub).glob(pattern))]

    blob = json.dumps({"version": CACHE_VERSION, "motion": runtime.motion.model_dump(mode="json"),
                       "grid": runtime.grid.model_dump(mode="json",
                                                       exclude={"intensity_feature"}),
                       "sequence": str(seq.seq_dir.resolve()), "poses": listing(".", "*.txt"),
                       "scans": listing("velodyne", "*.bin"),
                       "labels": listing("labels", "*.label")}, sort_keys=True)
    return cache_dir / f"{seq.name}-{hashlib.sha256(blob.encode()).hexdigest()[:16]}"


# Cache entries measured 1.6-2.2x their scans' size (three sequences, session 18)
CACHE_BYTES_PER_SCAN_BYTE = 3.0
CACHE_RESERVE_BYTES = 1 << 30   # left free for everything else on the disk


def check_cache_room(folder: Path, seq: KittiSequence) -> None:
    """Raise ``DatasetError`` if ``folder``'s disk lacks room for ``seq``'s cache entry."""
    scans = sum(p.stat().st_size for p in (seq.seq_dir / "velodyne").glob("*.bin"))
    need = int(CACHE_BYTES_PER_SCAN_BYTE * scans) + CACHE_RESERVE_BYTES
    free = shutil.disk_usage(folder).free
    if free < need:
        raise DatasetError(f"{folder}: {free / 1e9:.1f} GB free, caching {seq.seq_dir} needs about "
                           f"{need / 1e9:.1f} GB (1 GB of it kept free); free disk space or "
                           f"point data.cache_dir at another disk")


def _save_frame(path: Path, data: FrameData) -> None:
    """Write a scan; motion is stored sparsely (rows with any non-zero channel)."""
    rows = np.flatnonzero(data.motion.any(axis=1)).astype(np.int64)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, points=data.points, labels=data.labels, channels=data.motion.shape[1],
             motion_rows=rows, motion_values=data.motion[rows])
    os.replace(tmp, path)


def _write_json(path: Path, obj: object) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj))
    os.replace(tmp, path)


def compute_sequence(seq_dir: Path, runtime: MotionBEVConfig, cache_dir: Path | None = None,
                     on_frame: Callable[[], None] | None = None) -> SequenceSet:
    """Motion channels and class counts of one sequence, kept in memory or written to the cache
    (an already complete cache entry is read instead of recomputed)."""
    seq = KittiSequence(seq_dir)
    folder = cache_folder(cache_dir, seq, runtime) if cache_dir is not None else None
    if folder is not None and (folder / "meta.json").is_file():
        return load_cached(folder, seq)
    grid = PolarGrid(runtime.grid)
    frames, meta_frames = [], []
    counts, nonfinite = np.zeros(NUM_CLASSES, dtype=np.int64), 0
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        check_cache_room(folder, seq)
    for name, data, dropped in motion_frames(seq, runtime):
        frame_counts = frame_class_counts(data, grid)
        counts += frame_counts
        nonfinite += dropped
        if folder is None:
            frames.append(FrameRef(seq.name, name, data=data))
        else:
            _save_frame(folder / f"{name}.npz", data)
            frames.append(FrameRef(seq.name, name, path=folder / f"{name}.npz"))
            meta_frames.append({"name": name, "counts": frame_counts.tolist()})
        if on_frame is not None:
            on_frame()
    if folder is not None:
        _write_json(folder / "meta.json", {"version": CACHE_VERSION, "frames": meta_frames,
                                           "nonfinite_points": nonfinite})
    return SequenceSet(seq.seq_dir, frames, counts, nonfinite)


def load_cached(folder: Path, seq: KittiSequence) -> SequenceSet:
    """Read a complete cache entry written by compute_sequence."""
    path = folder / "meta.json"
    try:
        meta = json.loads(path.read_text())
        entries = meta["frames"]
        frames = [FrameRef(seq.name, e["name"], path=folder / f"{e['name']}.npz") for e in entries]
        counts = np.array([e["counts"] for e in entries], dtype=np.int64).reshape(-1, NUM_CLASSES)
        nonfinite = int(meta["nonfinite_points"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DatasetError(f"{path}: unreadable cache entry ({exc}); delete {folder}") from exc
    missing = [e["name"] for e in entries if not (folder / f"{e['name']}.npz").is_file()]
    if missing or len(frames) != len(seq):
        raise DatasetError(f"{folder}: incomplete cache entry ({len(frames)} of {len(seq)} scans, "
                           f"missing {missing[:3]}); delete it to recompute")
    return SequenceSet(seq.seq_dir, frames, counts.sum(axis=0), nonfinite)


def prepare_sequences(seq_dirs: list[Path], runtime: MotionBEVConfig, cache_dir: Path | None,
                      rank: int = 0, world_size: int = 1,
                      barrier: Callable[[], None] = lambda: None,
                      on_frame: Callable[[], None] | None = None) -> list[SequenceSet]:
    """All sequences, ready to serve. With a cache and several processes, each rank computes
    its share of the sequences, then all read the cache; without a cache each rank computes all."""
    if cache_dir is None:
        return [compute_sequence(d, runtime, None, on_frame) for d in seq_dirs]
    for i, seq_dir in enumerate(seq_dirs):
        if i % world_size == rank:
            compute_sequence(seq_dir, runtime, cache_dir, on_frame)
    barrier()
    return [compute_sequence(d, runtime, cache_dir) for d in seq_dirs]


@dataclass
class Sample:
    """One scan, projected and with targets, as the network sees it (in-grid points only)."""

    features: np.ndarray     # float32 [K, 9]
    motion: np.ndarray       # float32 [K, C]
    index: np.ndarray        # int64 [K, 3]
    representative: np.ndarray  # int64 [V]: one point per occupied voxel (into the K rows)
    target: np.ndarray       # int64 [V]
    weight: np.ndarray       # float32 [V]: the voxels' loss weights
    keep: np.ndarray         # bool [M]: which of the scan's points are the K rows
    labels: np.ndarray       # uint32 [M]: raw labels of all (finite) points
    xyz: np.ndarray          # float32 [M, 3]: the (augmented) points, for range bands


@dataclass
class Batch:
    """Samples concatenated for the network; ``representative`` indexes the batch rows."""

    features: torch.Tensor
    motion: torch.Tensor
    index: torch.Tensor
    batch_index: torch.Tensor
    representative: torch.Tensor
    target: torch.Tensor
    weight: torch.Tensor
    batch_size: int
    samples: list[Sample] = field(default_factory=list)

    def to(self, device: torch.device) -> Batch:
        tensors = {k: getattr(self, k).to(device, non_blocking=True) for k in
                   ("features", "motion", "index", "batch_index", "representative", "target",
                    "weight")}
        return Batch(**tensors, batch_size=self.batch_size, samples=self.samples)


class MosDataset(torch.utils.data.Dataset):
    """Scans of several sequences; augmentation is drawn from (seed, epoch, item);
    ``group_weights`` / ``standing_weights``: the loss weight of moving / static voxels by the
    road-user group of their points (``LossConfig``)."""

    def __init__(self, frames: list[FrameRef], runtime: MotionBEVConfig,
                 augment: AugmentConfig | None = None, seed: int = 0,
                 group_weights: Mapping[RoadUserGroup, float] | None = None,
                 standing_weights: Mapping[RoadUserGroup, float] | None = None) -> None:
        self.frames = frames
        self.grid = PolarGrid(runtime.grid)
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        # indexed by road_user_group + 1 (0: no group); for moving points and static points
        self._weights = {MOS_MOVING: _group_table(group_weights),
                         MOS_STATIC: _group_table(standing_weights)}

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> Sample:
        data = self.frames[i].load()
        xyz, value, motion = data.points[:, :3], data.points[:, 3], data.motion
        blank = None
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, self.epoch, i])
            original = xyz
            xyz = sample_augment(self.augment, rng).apply(xyz)
            gain = sample_intensity(self.augment, rng)
            if gain is not None:
                value = np.clip(value * np.float32(gain), 0.0, 1.0)
            blank = sample_blank_mask(self.augment, original, rng)
        proj = self.grid.project(xyz, value)
        keep = proj.in_grid
        mos = mos_classes(data.labels[keep])
        if blank is not None:
            motion = np.where(blank[:, None], np.float32(0), motion)
            mos = np.where(blank[keep] & (mos == MOS_MOVING), MOS_STATIC, mos).astype(mos.dtype)
        targets = voxel_targets(proj.voxel_key[keep], mos, self._point_weight(data.labels[keep],
                                                                              mos))
        return Sample(proj.features[keep], motion[keep], proj.index[keep],
                      targets.representative, targets.target, targets.weight, keep, data.labels,
                      xyz)

    def _point_weight(self, raw: np.ndarray, mos: np.ndarray) -> np.ndarray | None:
        """Each point's loss weight by its road-user group, from the table of its class."""
        if all(table is None for table in self._weights.values()):
            return None
        group = road_user_group(raw) + 1
        weight = np.ones(len(raw), np.float32)
        for cls, table in self._weights.items():
            if table is not None:
                weight = np.where(mos == cls, table[group], weight)
        return weight


def _group_table(weights: Mapping[RoadUserGroup, float] | None) -> np.ndarray | None:
    """float32 [1 + groups]: 1 (no group), then each group's weight (1 if not named)."""
    if not weights:
        return None
    return np.array([1.0, *(weights.get(g, 1.0) for g in ROAD_USER_GROUPS)], np.float32)


def collate(samples: list[Sample]) -> Batch:
    sizes = [len(s.features) for s in samples]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)

    def cat(name: str) -> torch.Tensor:
        return torch.from_numpy(np.concatenate([getattr(s, name) for s in samples]))

    return Batch(
        features=cat("features"), motion=cat("motion"), index=cat("index"),
        batch_index=torch.from_numpy(np.repeat(np.arange(len(samples), dtype=np.int64), sizes)),
        representative=torch.from_numpy(np.concatenate(
            [s.representative + o for s, o in zip(samples, offsets, strict=True)])),
        target=cat("target"), weight=cat("weight"), batch_size=len(samples), samples=samples)
