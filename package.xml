<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>motionbev_ros</name>
  <version>0.1.0</version>
  <description>Online moving-object segmentation of LiDAR scans (MotionBEV): labeled, moving and static PointCloud2 outputs for SLAM.</description>
  <maintainer email="maintainers@motionbev.dev">motionbev developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/motionbev.launch.py; rviz2 is optional (rviz:=true): apt install ros-jazzy-rviz2 -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- TF: base <- sensor lookup and the KISS-ICP odom -> base broadcast (used when importable) -->
  <exec_depend>tf2_ros_py</exec_depend>

  <!-- Python dependencies with rosdep keys. Debian/Ubuntu packages may be older than
       requirements.txt asks (pydantic >= 2.6, typer >= 0.12): the README's pip step installs
       requirements.txt, which also brings what has no rosdep key at all:
       torch (CPU wheel), numba (>= 0.61, newer than apt's), kiss-icp, rosbags, mcap, mcap-ros1-support, velodyne-decoder. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-typer</exec_depend>
  <exec_depend>python3-rich</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
