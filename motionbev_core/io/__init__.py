"""Recordings in and out: bags (reader, writer, messages), the PointCloud2 codec, SemanticKITTI."""

from typing import Literal

StorageName = Literal["mcap", "sqlite3"]
"""The rosbag2 storage plugins that the bag writer can write."""
