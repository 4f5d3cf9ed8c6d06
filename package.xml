<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sph_ros</name>
  <version>0.1.0</version>
  <description>Water in a tank simulated with SPH (Numba), published as a PointCloud2 and driven by ROS 2 commands.</description>
  <maintainer email="maintainers@sph-ros.org">sph_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip-only, no rosdep key: mcap (MCAP writer/reader, PyPI "mcap"), rerun-sdk (Rerun
       logging, PyPI "rerun-sdk") and pysplashsurf (the ~/surface mesh, PyPI "pysplashsurf");
       requirements.txt pins them with the rest -->
  <!-- optional, full ROS installs only (none on PyPI): the static transform on /tf_static,
       launch/tank.launch.py and its RViz -->
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>rviz2</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- pip-only test tools: rosbags (an independent MCAP/CDR reader) and ruff (lint) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
