"""The compiled column loops of the CPU inference path equal the network's torch versions."""

from __future__ import annotations

import numpy as np
import torch
from helpers.models import TINY, random_inputs, random_net

from motionbev_core.model import network
from motionbev_core.model.columns import column_max, occupied_columns, point_margins


def test_occupied_columns_equal_unique():
    keys = np.random.default_rng(0).integers(0, 700, 5000)
    columns, inverse = occupied_columns(keys, 1000)
    ref_columns, ref_inverse = np.unique(keys, return_inverse=True)
    np.testing.assert_array_equal(columns, ref_columns)
    np.testing.assert_array_equal(inverse, ref_inverse)
    empty_columns, empty_inverse = occupied_columns(np.zeros(0, np.int64), 10)
    assert empty_columns.shape == (0,) and empty_inverse.shape == (0,)


def test_column_max_equals_the_networks():
    rng = np.random.default_rng(1)
    values = rng.normal(size=(3000, 5)).astype(np.float32)
    inverse = rng.integers(0, 40, 3000)
    ref = network.column_max(torch.from_numpy(values), torch.from_numpy(inverse), 41)
    np.testing.assert_array_equal(column_max(values, inverse, 41), ref.numpy())
    assert np.isneginf(column_max(values, inverse, 41)[40]).all()   # a column without points


def test_staged_inference_equals_the_scripted_forward():
    """point_features -> column max -> column_logits -> per-point margin, as the predictor runs
    them, against the scripted forward's logits."""
    net = torch.jit.script(random_net())
    feat, motion, index, batch, _ = random_inputs(TINY, 900)
    h, w, _ = TINY.grid_size
    with torch.no_grad():
        logits = net(feat, motion, index, batch, 1)
        columns, inverse = occupied_columns((index[:, 0] * w + index[:, 1]).numpy(), h * w)
        pooled = column_max(net.point_features(feat).numpy(), inverse, len(columns))
        motion_max = column_max(motion.numpy(), inverse, len(columns))
        head = net.column_logits(torch.from_numpy(pooled), torch.from_numpy(motion_max),
                                 torch.from_numpy(columns), 1).numpy()
    margin = point_margins(head, inverse, index[:, 2].numpy())
    np.testing.assert_array_equal(margin, (logits[:, 1] - logits[:, 0]).numpy())
