"""Launch motionbev_node (and optionally RViz) with the installed parameter file.

Full ROS 2 installs only (launch, launch_ros; rviz2 for ``rviz:=true``)::

    ros2 launch motionbev_ros motionbev.launch.py points:=/ouster/points odom:=/odom \\
        use_sim_time:=true rviz:=true fixed_frame:=os_sensor
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("motionbev_ros")
    args = {
        "params_file": (os.path.join(share, "config", "motionbev.yaml"), "node parameter YAML"),
        "use_sim_time": ("false", "take time from /clock (bag replay with --clock)"),
        "points": ("points", "PointCloud2 input topic (remaps ~points)"),
        "odom": ("odom", "Odometry input topic, pose_source: odometry (remaps ~odom)"),
        "namespace": ("", "namespace of the node and its outputs"),
        "rviz": ("false", "also start rviz2 with the installed config/motionbev.rviz"),
        "rviz_config": (os.path.join(share, "config", "motionbev.rviz"), "RViz config file"),
        "fixed_frame": ("base_link", "RViz fixed frame (the cloud frame when there is no TF)"),
        "respawn": ("true", "restart the node 2 s after it exits (exit code 1: its worker "
                            "could not go on)"),
    }
    config = {name: LaunchConfiguration(name) for name in args}
    sim_time = {"use_sim_time": ParameterValue(config["use_sim_time"], value_type=bool)}
    node = Node(
        package="motionbev_ros",
        executable="motionbev_node",
        name="motionbev",
        namespace=config["namespace"],
        parameters=[config["params_file"], sim_time],
        remappings=[("points", config["points"]), ("odom", config["odom"])],
        output="screen",
        emulate_tty=True,
        respawn=config["respawn"],
        respawn_delay=2.0,
    )
    rviz = Node(
        package="rviz2",
        executable="rviz2",
        name="rviz2",
        arguments=["-d", config["rviz_config"], "-f", config["fixed_frame"]],
        parameters=[sim_time],
        condition=IfCondition(config["rviz"]),
    )
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in args.items()] + [node, rviz])
