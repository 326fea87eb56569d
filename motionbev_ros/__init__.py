"""motionbev_ros: the ROS 2 node and the ROS-side commands of motionbev.

Importing the package tunes glibc malloc (:func:`motionbev_core.allocator.tune`) before the
node's modules import numpy, torch and rclpy: its one-arena setting holds only for threads that
have not allocated yet, and numpy and rclpy start threads when imported.
"""

from motionbev_core import allocator

allocator.tune()
