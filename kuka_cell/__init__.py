"""kuka_cell: a ROS 2 robot cell where a learned agent drives a simulated Kuka IIWA.

Layers, each importing only the ones below it (``.importlinter``): ``base`` (the interface contract, CDR,
parameters, images, paths, cards, processes), ``sim`` (the cells and sim_node), ``perception`` (the VAEs and
perception_node), ``agent`` (the policies, training, evaluation and agent_node) and ``apps`` (the command line,
the demos, the results pages, the dataset and bag tools).
"""
__version__ = "0.2.0"
