"""ros2 launch kuka_cell visual_loop.launch.py [world:=kuka|reacher] [real_cell:=twist|trajectory|gripper_shift]:
sim_node, perception_node and agent_node (and, for the real-cell rehearsal, the arm bridge).

The nodes and their parameters come from ``cell_apps.graph.visual_loop`` or ``real_cell_loop`` (the same lists
``kuka-cell demo`` and ``kuka-cell demo --real-cell`` start as processes on a pip install), with the bundled models.
"""
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def _nodes(context):
    from cell_apps.graph import real_cell_loop, visual_loop
    world = LaunchConfiguration("world").perform(context)
    real_cell = LaunchConfiguration("real_cell").perform(context)
    nodes = real_cell_loop(world, command=real_cell) if real_cell else visual_loop(world)
    return [Node(package=n.package, executable=n.executable, name=n.name, output="screen",
                 parameters=[n.parameters]) for n in nodes]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("world", default_value="kuka", description="kuka or reacher"),
        DeclareLaunchArgument("real_cell", default_value="", description="empty: the simulator's whole contract; "
                              "twist, trajectory or gripper_shift: the real-cell rehearsal with that command"),
        OpaqueFunction(function=_nodes),
    ])
