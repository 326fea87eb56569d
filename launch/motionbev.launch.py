"""Launch motionbev_node with the installed parameter file (full ROS 2 installs only).

    ros2 launch motionbev_ros motionbev.launch.py points:=/velodyne_points odom:=/odom
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("motionbev_ros")
    args = {
        "params_file": (os.path.join(share, "config", "motionbev.yaml"), "node parameter YAML"),
        "points": ("points", "PointCloud2 input topic"),
        "odom": ("odom", "Odometry input topic (pose_source: odometry)"),
        "namespace": ("", "namespace of the node and its outputs"),
    }
    node = Node(
        package="motionbev_ros",
        executable="motionbev_node",
        name="motionbev",
        namespace=LaunchConfiguration("namespace"),
        parameters=[LaunchConfiguration("params_file")],
        remappings=[("points", LaunchConfiguration("points")),
                    ("odom", LaunchConfiguration("odom"))],
        output="screen",
        emulate_tty=True,
    )
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in args.items()] + [node])
