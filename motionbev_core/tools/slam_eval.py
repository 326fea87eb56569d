"""SLAM on our static clouds vs on the raw scans (``motionbev slam-eval``).

KISS-ICP runs twice over a SemanticKITTI-layout sequence with ground-truth poses: once on every
raw scan, once on the static output of the segmenter (exactly what ``~/static`` holds:
static points plus, by default, the valid points outside the model's grid). The segmenter is
fed the raw KISS-ICP poses (``pose_source: kiss_icp``, the live node's in-process odometry; then
they are the raw run) or the ground truth. Both trajectories are scored against the ground truth:

- ATE: RMSE of the positions after the rigid (rotation + translation, no scale) least-squares
  alignment of the whole trajectory to the ground truth;
- RPE: RMSE over consecutive frames of the translation (m) and rotation (deg) of
  ``inv(gt_rel) @ est_rel``, the relative-motion error.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from motionbev_core.errors import DatasetError
from motionbev_core.io.pointcloud2 import valid_xyz
from motionbev_core.io.semantickitti import KittiSequence
from motionbev_core.outputs import output_masks
from motionbev_core.poses.kiss_icp import KissIcpOdometry
from motionbev_core.scan import Result
from motionbev_core.segmenter import Segmenter
from motionbev_core.stream import StreamRunner
from motionbev_core.tools.run import kitti_pose_source


@dataclass(frozen=True)
class TrajectoryErrors:
    ate_m: float
    rpe_m: float
    rpe_deg: float


def rigid_alignment(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """The 4x4 rigid transform T minimising sum |T est_i - gt_i|^2 over positions [K, 3]."""
    mu_e, mu_g = est.mean(axis=0), gt.mean(axis=0)
    u, _, vt = np.linalg.svd((gt - mu_g).T @ (est - mu_e))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, mu_g - rot @ mu_e
    return out


def trajectory_errors(est: np.ndarray, gt: np.ndarray) -> TrajectoryErrors:
    """ATE and RPE of poses ``est`` against ``gt`` (both [K, 4, 4], K >= 2)."""
    if est.shape != gt.shape or len(est) < 2:
        raise DatasetError(f"need two trajectories of >= 2 poses, got {est.shape} / {gt.shape}")
    align = rigid_alignment(est[:, :3, 3], gt[:, :3, 3])
    ate = np.linalg.norm((align @ est)[:, :3, 3] - gt[:, :3, 3], axis=1)
    rel_est = np.linalg.inv(est[:-1]) @ est[1:]
    rel_gt = np.linalg.inv(gt[:-1]) @ gt[1:]
    err = np.linalg.inv(rel_gt) @ rel_est
    trans = np.linalg.norm(err[:, :3, 3], axis=1)
    cos = np.clip((np.trace(err[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    rot = np.degrees(np.arccos(cos))
    return TrajectoryErrors(*(float(np.sqrt(np.mean(v ** 2))) for v in (ate, trans, rot)))


@dataclass
class SlamEval:
    """Trajectories (T_first_sensor per frame) of the ground truth and of both KISS-ICP runs."""

    gt: np.ndarray
    raw: np.ndarray
    static: np.ndarray
    static_share: float  # points given to the static run / valid points, over the sequence

    def errors(self) -> dict[str, TrajectoryErrors]:
        return {"raw": trajectory_errors(self.raw, self.gt),
                "static": trajectory_errors(self.static, self.gt)}

    def aligned(self, which: str) -> np.ndarray:
        """Positions [K, 3] of ``raw`` or ``static`` rigidly aligned to the ground truth."""
        est = getattr(self, which)
        align = rigid_alignment(est[:, :3, 3], self.gt[:, :3, 3])
        return (align @ est)[:, :3, 3]


def slam_eval(seq: KittiSequence, segmenter: Segmenter, seg_poses: str = "kiss-icp",
              on_frame: Callable[[int, int], None] | None = None) -> SlamEval:
    """Run both KISS-ICP passes over ``seq`` (see the module docstring); the segmenter runs in
    the stream runner with ``seg_poses`` (:func:`kitti_pose_source`: ``kiss-icp`` or ``gt``)."""
    if len(seq) < 2:
        raise DatasetError(f"{seq.seq_dir}: slam-eval needs at least 2 scans, got {len(seq)}")
    runner: StreamRunner[int] = StreamRunner(segmenter, kitti_pose_source(seg_poses),
                                             lambda i: seq.frame(i).to_scan())
    raw_icp = KissIcpOdometry() if seg_poses == "gt" else None  # else: the runner's poses
    static_icp = KissIcpOdometry()
    raw, static = [], []
    kept = valid = 0

    def consume(results: list[Result]) -> None:
        nonlocal kept, valid
        for result in results:
            ok = valid_xyz(result.scan.xyz)
            _, keep = output_masks(result.label, ok, static_includes_out_of_range=True)
            kept, valid = kept + int(keep.sum()), valid + int(ok.sum())
            static.append(static_icp.register(result.scan.xyz[keep]))

    for i in range(len(seq)):
        step = runner.push(i)
        if step.scan is None or step.restarted:
            why = step.skipped.text if step.skipped is not None else "the stream restarted"
            raise DatasetError(f"{seq.seq_dir}: frame {i}: {why}; slam-eval needs every frame")
        pose = step.scan.pose
        assert pose is not None, "the stream runner poses every scan it returns"
        raw.append(pose if raw_icp is None else raw_icp.register(step.scan.xyz))
        consume(step.results)
        if on_frame is not None:
            on_frame(i + 1, len(seq))
    consume(runner.flush())
    gt = np.linalg.inv(seq.poses[0]) @ seq.poses
    return SlamEval(gt, np.stack(raw), np.stack(static), kept / max(valid, 1))
