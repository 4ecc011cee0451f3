"""The applications: ``kuka-cell`` (the command line), the two demos, the live view, the VAE dataset tool and
the rosbag2 tools. They may use every layer below."""

import cell_base  # noqa: F401, E402  (first: a program's clean stop on signals, cell_base.signals)
