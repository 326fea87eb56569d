"""Fuzz the PointCloud2 decoder: whatever the fields, offsets, datatypes, counts, steps,
endianness, heights and data lengths, it returns a Scan of exactly width x height points or
raises the codec's typed error, never anything else."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motionbev_core.errors import CloudFormatError
from motionbev_core.io.pointcloud2 import to_scan

SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
EXTRA_NAMES = ("intensity", "reflectivity", "i", "t", "time", "timestamp", "ring", "label",
               "moving_prob", "ambient")
MUTATIONS = ("none", "none", "none", "offset", "datatype", "count", "name", "point_step",
             "row_step", "data", "shape")


def _field(name: str, offset: int, datatype: int, count: int = 1) -> SimpleNamespace:
    return SimpleNamespace(name=name, offset=offset, datatype=datatype, count=count)


@st.composite
def clouds(draw):
    """A well-formed cloud (x, y, z float, random extra fields, padding, random bytes), then
    most of the time one malformation: a field's offset, datatype, count or name, the steps,
    the data length or the shape."""
    fields, end = [], 0
    extras = draw(st.lists(st.sampled_from(EXTRA_NAMES), unique=True, max_size=4))
    for name in ("x", "y", "z", *extras):
        datatype = draw(st.sampled_from((7, 8)) if name in "xyz" else st.integers(1, 8))
        count = 1 if name in "xyz" else draw(st.integers(1, 3))
        fields.append(_field(name, end, datatype, count))
        end += SIZES[datatype] * count + draw(st.sampled_from((0, 0, 1, 4)))
    fields = draw(st.permutations(fields))
    point_step = end + draw(st.sampled_from((0, 0, 3, 8)))
    height, width = draw(st.integers(0, 3)), draw(st.integers(0, 6))
    row_step = width * point_step + draw(st.sampled_from((0, 0, 0, 1, 7)))
    size = row_step * height
    mutation = draw(st.sampled_from(MUTATIONS))
    k = draw(st.integers(0, len(fields) - 1))
    if mutation == "offset":
        fields[k].offset = draw(st.one_of(st.integers(-8, -1), st.integers(0, point_step + 8)))
    elif mutation == "datatype":
        fields[k].datatype = draw(st.integers(-1, 10))
    elif mutation == "count":
        fields[k].count = draw(st.integers(-2, 4))
    elif mutation == "name":
        fields[k].name = draw(st.sampled_from(("", "x", "y", "z", *EXTRA_NAMES)))
    elif mutation == "point_step":
        point_step = draw(st.integers(-4, 2 * point_step + 4))
    elif mutation == "row_step":
        row_step = draw(st.integers(-4, 2 * row_step + 4))
    elif mutation == "data":
        size = draw(st.integers(0, size + 64))
    elif mutation == "shape":
        height, width = draw(st.integers(-2, 4)), draw(st.integers(-2, 7))
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=2), frame_id="lidar"),
        height=height, width=width, fields=fields, is_bigendian=draw(st.booleans()),
        point_step=point_step, row_step=row_step, data=draw(st.binary(min_size=size,
                                                                     max_size=size)),
        is_dense=draw(st.booleans()))


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(clouds())
def test_decoder_returns_every_point_or_a_typed_error(msg):
    try:
        with np.errstate(all="ignore"):
            scan = to_scan(msg)
    except CloudFormatError:
        return
    n = msg.width * msg.height
    assert len(scan) == n and scan.xyz.shape == (n, 3) and len(scan.fields) == n
    for per_point in (scan.intensity, scan.time):
        assert per_point is None or len(per_point) == n
    invalid = ~np.isfinite(scan.xyz).all(axis=1)
    assert not ((scan.xyz == 0).all(axis=1) & ~invalid).any()  # (0,0,0) became NaN
