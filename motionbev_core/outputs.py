"""What the node and the bag tool publish: the moving/static split, the three output clouds,
and the bag topic names."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from motionbev_core.errors import CloudFormatError, ScanError
from motionbev_core.io.pointcloud2 import CloudFactory, encode, valid_xyz, xyz_of
from motionbev_core.scan import LABEL_MOVING, LABEL_STATIC, LABEL_UNKNOWN, Result

_KNOWN_LABELS = np.zeros(256, dtype=bool)
_KNOWN_LABELS[[LABEL_STATIC, LABEL_MOVING, LABEL_UNKNOWN]] = True


def split_records(
    records: np.ndarray,
    label: np.ndarray,
    static_includes_out_of_range: bool = True,
    valid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Indices (input order) of the moving and the static output clouds.

    moving = valid points labelled 1; static = valid points labelled 0, plus (when the flag is
    set) valid points labelled 255 (outside the grid). Invalid points (:func:`valid_xyz`, computed
    from ``records`` unless given) are in neither; the two sets are disjoint.
    """
    label = np.asarray(label)
    if label.shape != (len(records),):
        raise CloudFormatError(f"label has shape {label.shape}, expected [{len(records)}]")
    bad = ~_KNOWN_LABELS[label] if label.dtype == np.uint8 else \
        ~np.isin(label, (LABEL_STATIC, LABEL_MOVING, LABEL_UNKNOWN))
    if bad.any():
        raise CloudFormatError(f"label has values outside {{0, 1, 255}}: {np.unique(label[bad])}")
    if valid is None:
        valid = valid_xyz(xyz_of(records))
    moving, static = output_masks(label, valid, static_includes_out_of_range)
    return np.flatnonzero(moving), np.flatnonzero(static)


OUTPUT_CLOUDS = ("labeled", "moving", "static")
OUTPUT_FIELDS = ("label", "moving_prob")


def without_output_fields(records: np.ndarray) -> np.ndarray:
    """``records`` less any field named like one we add (:data:`OUTPUT_FIELDS`): a labelled
    cloud fed back in (one node's ``~/labeled`` into another) is labelled again, its old
    ``label`` / ``moving_prob`` (and, with a ``label``, its ``rgb``) replaced by ours. A view:
    the old values' bytes stay in the point as unnamed padding."""
    all_names = records.dtype.names or ()
    ours = OUTPUT_FIELDS + ("rgb",) if "label" in all_names else OUTPUT_FIELDS
    names = [n for n in all_names if n not in ours]
    if len(names) == len(all_names):
        return records
    fields: Mapping[str, tuple] = records.dtype.fields or {}
    return records.view(np.dtype({"names": names, "formats": [fields[n][0] for n in names],
                                  "offsets": [fields[n][1] for n in names],
                                  "itemsize": records.dtype.itemsize}))

# The `rgb` field of ~/labeled (PCL's packed float32 0x00RRGGBB): what RViz's RGB8 and Foxglove's
# "rgb" colour modes show, with unknown apart from static and moving.
LABEL_COLORS = {LABEL_STATIC: 0xB4B4B4, LABEL_MOVING: 0xFF2020, LABEL_UNKNOWN: 0x3070FF}


def label_rgb(label: np.ndarray) -> np.ndarray:
    """float32 [N] packed colours of ``label`` (:data:`LABEL_COLORS`)."""
    lut = np.zeros(256, dtype=np.uint32)
    for value, color in LABEL_COLORS.items():
        lut[value] = color
    return lut[np.asarray(label, dtype=np.uint8)].view(np.float32)


def labeled_fields(records: np.ndarray, result: Result) -> dict[str, np.ndarray]:
    """The fields ~/labeled appends: label, moving_prob, and rgb unless the input has one."""
    extra = {"label": result.label, "moving_prob": result.moving_prob}
    if "rgb" not in (records.dtype.names or ()):
        extra["rgb"] = label_rgb(result.label)
    return extra


def result_clouds(result: Result, factory: CloudFactory, static_includes_out_of_range: bool = True,
                  which: tuple[str, ...] = OUTPUT_CLOUDS) -> dict[str, Any]:
    """The output clouds of a result (labeled: every point + label + moving_prob + rgb, as
    organised as the input; moving; static: unorganised), each with the header of the scan it
    labels. Input fields named ``label`` or ``moving_prob`` are replaced
    (:func:`without_output_fields`)."""
    scan = result.scan
    if scan.fields is None:
        raise ScanError("result scan carries no input records (Scan.fields) to encode")
    records = without_output_fields(scan.fields)
    clouds: dict[str, Any] = {}
    if "labeled" in which:
        invalid = ~scan.finite  # only these can be non-finite (the others are valid points)
        dense = not invalid.any() or bool(np.isfinite(xyz_of(records[invalid])).all())
        clouds["labeled"] = encode(records, labeled_fields(records, result),
                                   scan.header, factory, shape=scan.shape, is_dense=dense)
    if "moving" in which or "static" in which:
        moving, static = split_records(records, result.label, static_includes_out_of_range,
                                       valid=scan.finite)
        for name, idx in (("moving", moving), ("static", static)):
            if name in which:
                # valid points only, so finite: no need to look
                clouds[name] = encode(records, {}, scan.header, factory, is_dense=True,
                                      rows=idx)
    return clouds



def output_masks(label: np.ndarray, valid: np.ndarray,
                 static_includes_out_of_range: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The split of DESIGN.md: (moving, static) bool masks. Moving = valid points labelled 1;
    static = valid points labelled 0, plus valid unknown (outside the grid) ones when asked.
    Invalid points are in neither; the two are disjoint."""
    static = label == LABEL_STATIC
    if static_includes_out_of_range:
        static |= label == LABEL_UNKNOWN
    return valid & (label == LABEL_MOVING), valid & static

MOS_TOPICS = {"labeled": "/mos/labeled", "moving": "/mos/moving", "static": "/mos/static"}
MOS_ODOM_TOPIC = "/mos/odometry"
