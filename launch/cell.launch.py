"""The tracker of a robot cell, for installations that have ``ros2 launch``.

    ros2 launch gap_tracking cell.launch.py [namespace:=cell1] [camera:=/path/my_camera.yaml]
        [debug_image:=false]

Starts the ``tracker`` executable: ``gap_measurement``, ``gap_estimator`` and
``offset_command`` in one process (in-process delivery between them), with the
package's ``gap_tracking.yaml``, then ``tracker.yaml`` (a live cell's settings), then
``camera`` (your camera's block from ``gap-tracking calibrate``; by default the main
file again, which changes nothing), and ``debug_image`` beside it (the annotated frame
and markers for RViz; ``debug_image:=false`` leaves it out). Your camera driver publishes
/camera/ir/image_raw, your robot interface reads /welding_head/cmd_offset (or
cmd_twist), both under ``namespace``. The same as ``gap-tracking launch --nodes
gap_measurement,gap_estimator,offset_command [--namespace NS] [--config CAM.yaml]``.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """The tracker process with its parameter files, under the namespace argument."""
    config = os.path.join(get_package_share_directory("gap_tracking"), "config")
    main = os.path.join(config, "gap_tracking.yaml")
    parameters = [main, os.path.join(config, "tracker.yaml"), LaunchConfiguration("camera")]
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="",
                              description="every node and topic under this namespace"),
        DeclareLaunchArgument("camera", default_value=main,
                              description="your camera's parameter file (calibrate --out)"),
        DeclareLaunchArgument("debug_image", default_value="true",
                              description="also publish /gap/debug_image and /gap/markers"),
        # No name=: one process runs three nodes, and a name would rename all three.
        Node(package="gap_tracking", executable="tracker",
             namespace=LaunchConfiguration("namespace"), output="screen",
             parameters=parameters),
        Node(package="gap_tracking", executable="debug_image",
             namespace=LaunchConfiguration("namespace"), output="screen",
             parameters=parameters, condition=IfCondition(LaunchConfiguration("debug_image"))),
    ])
