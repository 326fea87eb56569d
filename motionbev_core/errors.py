"""Typed errors raised by the core. Every one carries an actionable message."""


class MotionBEVError(Exception):
    """Base class of every error the core raises on purpose."""


class ConfigError(MotionBEVError, ValueError):
    """A configuration value is invalid; the message names the field."""


class ScanError(MotionBEVError, ValueError):
    """A scan has the wrong shape, dtype or content."""


class PoseError(MotionBEVError, ValueError):
    """A pose is not a finite rigid 4x4 transform."""


class PoseUnavailable(MotionBEVError):
    """No pose can be produced for the requested stamp."""


class CloudFormatError(MotionBEVError, ValueError):
    """A PointCloud2 message cannot be decoded."""


class ModelConfigError(MotionBEVError):
    """A model file is missing, corrupt, or does not match the runtime config."""


class CheckpointError(MotionBEVError):
    """An authors' checkpoint cannot be imported (missing/unexpected/mis-shaped keys)."""


class DatasetError(MotionBEVError):
    """A dataset folder or file is missing or malformed."""


class BagError(MotionBEVError):
    """A bag cannot be read or written as asked."""


class TrainingError(MotionBEVError):
    """Training cannot go on (e.g. the loss diverged)."""


class OutputError(MotionBEVError):
    """An output path cannot be written (missing, read-only or not ours to replace)."""
