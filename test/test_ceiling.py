"""The grid ceiling: each point labelled by its voxel's (or column's) training target."""

from __future__ import annotations

import json

import numpy as np

from motionbev_core.config import GridConfig
from motionbev_core.grid import PolarGrid
from motionbev_core.io.semantickitti import write_sequence
from motionbev_core.scan import LABEL_MOVING, LABEL_UNKNOWN
from motionbev_core.sim.classes import BUILDING, CAR, MOVING_CLASS
from motionbev_core.training.ceiling import ceiling_labels, main
from motionbev_core.training.simdata import MANIFEST

MOVING_CAR, WALL, UNLABELED = MOVING_CLASS[CAR], BUILDING, 0
# cells of 1 m, 45 deg and 2 m over 2-12 m and z -2..2 (bins - 1 intervals, as the authors')
GRID = PolarGrid(GridConfig(rho_min=2, rho_max=12, z_min=-2, z_max=2, rho_bins=11, phi_bins=9,
                            z_bins=3, mask_out_of_grid=True))


def test_points_take_their_voxel_or_column_target_and_outside_points_are_unknown():
    xyz = np.array([[5.5, 0.1, 1.0],    # voxel A: a moving car point ...
                    [5.5, 0.2, 1.5],    # ... and another: A is moving
                    [5.5, 0.3, 0.5],    # ... and a wall point: 2 of 3 moving
                    [5.5, 0.1, -1.0],   # the same column, the lower voxel: a wall alone
                    [9.5, 0.1, -1.0],   # a moving point alone in its column ...
                    [9.5, 0.2, -1.1],   # ... and an unlabelled one: it does not vote
                    [7.5, 0.1, 1.0],    # a column of a moving and a wall point: a tie
                    [7.5, 0.1, -1.0],
                    [20.0, 0.0, 0.0]],  # beyond rho_max
                   dtype=np.float32)
    raw = np.array([MOVING_CAR, MOVING_CAR, WALL, WALL, MOVING_CAR, UNLABELED, MOVING_CAR, WALL,
                    MOVING_CAR], np.uint32)
    voxel = ceiling_labels(GRID, xyz, raw, "voxel")
    column = ceiling_labels(GRID, xyz, raw, "column")
    m, s, u = LABEL_MOVING, 0, LABEL_UNKNOWN
    assert voxel.tolist() == [m, m, m, s, m, m, m, s, u]
    assert column.tolist() == [m, m, m, m, m, m, m, m, u]   # 2 moving of 4, 1 of 2: ties


def test_main_scores_a_split_on_the_model_grid_and_the_authors_grid(tmp_path, capsys):
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(2):
        pts = np.c_[rng.uniform(-30, 30, (400, 2)), rng.uniform(-1.5, 1.0, 400), np.zeros(400)]
        raw = np.where(np.arange(400) < 40, MOVING_CAR, WALL).astype(np.uint32)
        frames.append((pts.astype(np.float32), raw, np.eye(4)))
    write_sequence(tmp_path / "split" / "sequences" / "00", frames, [0.0, 0.1])
    (tmp_path / "split" / MANIFEST).write_text(json.dumps(
        [{"name": "00", "sensor": "hdl64", "family": "cruise"}]))
    out = tmp_path / "ceiling.json"
    main([str(tmp_path / "split"), "--out", str(out)])
    report = json.loads(out.read_text())
    assert set(report) == {"model voxel", "model column", "authors voxel", "authors column"}
    for name, entry in report.items():
        assert entry["frames"] == 2
        tp, fp, fn = (entry["scores"]["all"][k] for k in ("tp", "fp", "fn"))
        assert tp + fn == 80, name       # every moving point counted once a frame
        assert tp > 0
    # the coarser grid mixes more moving and static points into one voxel than the authors'
    assert report["model voxel"]["scores"]["all"]["iou"] <= \
        report["authors voxel"]["scores"]["all"]["iou"]
    assert "model grid: 160 x 128 x 16" in capsys.readouterr().out
