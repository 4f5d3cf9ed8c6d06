"""The tank with its config file, and RViz showing it (full ROS installs: ``launch`` and
``rviz2`` are not on PyPI).

    ros2 launch sph_ros tank.launch.py                       # tank + RViz
    ros2 launch sph_ros tank.launch.py rviz:=false scene:=dam_break_3d   # the thesis model
"""
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = Path(get_package_share_directory("sph_ros"))
    config = LaunchConfiguration("config")
    return LaunchDescription([
        DeclareLaunchArgument("config", default_value=str(share / "config" / "tank.yaml"),
                              description="parameter file of the tank node"),
        DeclareLaunchArgument("scene", default_value="dam_break_3d_water",
                              description="scene name (config/scenes) or path to a scene YAML"),
        DeclareLaunchArgument("parent_frame", default_value="world",
                              description="frame the tank hangs from (static transform to 'tank')"),
        DeclareLaunchArgument("rviz", default_value="true", description="start RViz with rviz/tank.rviz"),
        Node(package="sph_ros", executable="tank", name="tank", output="screen",
             parameters=[config, {"scene": LaunchConfiguration("scene"),
                                  "parent_frame": LaunchConfiguration("parent_frame")}]),
        Node(package="rviz2", executable="rviz2", name="rviz2", output="log",
             arguments=["-d", str(share / "rviz" / "tank.rviz")],
             condition=IfCondition(LaunchConfiguration("rviz"))),
    ])
