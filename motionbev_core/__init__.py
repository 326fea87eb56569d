"""motionbev_core: ROS-free MotionBEV moving-object segmentation (numpy + torch)."""

__version__ = "0.1.0"
