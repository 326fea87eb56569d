"""Where the real recordings in ../shared live (tests skip when the folder is absent)."""

from pathlib import Path

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
DATA = SHARED / "data"
REFERENCE = SHARED / "reference"
OUSTER_MCAP = DATA / "pointcloudset-ouster-os1-mcap" / "test.mcap"
KITTI_SEQ = DATA / "semantickitti-seq00-frames000-009" / "sequences" / "00"
