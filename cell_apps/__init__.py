"""The applications: ``kuka-cell`` (the command line), the two demos, the live view, the VAE dataset tool and
the rosbag2 tools. They may use every layer below."""
