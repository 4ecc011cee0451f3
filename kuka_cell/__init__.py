"""kuka_cell: the ROS 2 side of the cell (command line, message conversion, bag tools)."""
__version__ = "0.1.0"
