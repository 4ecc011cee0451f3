"""ros2 launch kuka_cell visual_loop.launch.py [world:=kuka|reacher]: sim_node, perception_node and agent_node.

The nodes and their parameters come from ``kuka_cell.apps.graph.visual_loop`` (the same list
``kuka-cell demo`` starts as processes on a pip install), with the bundled models.
"""
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def _nodes(context):
    from kuka_cell.apps.graph import visual_loop

    world = LaunchConfiguration("world").perform(context)
    return [Node(package=n.package, executable=n.executable, name=n.name, output="screen",
                 parameters=[n.parameters]) for n in visual_loop(world)]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("world", default_value="kuka", description="kuka or reacher"),
        OpaqueFunction(function=_nodes),
    ])
