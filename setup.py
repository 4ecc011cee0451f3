"""ament_python package ``kuka_cell``: builds with colcon on a full ROS 2 install, or
``pip install -e .`` into the project's environment (scripts/setup.sh)."""
from setuptools import find_packages, setup

PACKAGE = "kuka_cell"
TOP_LEVEL = ("cell_base", "kuka_sim", "perception_vae", "rl_agent", "arm_bridge", "thesis_harness", "cell_apps")
"""The Python packages, in their layers from the bottom (``.importlinter``)."""
NODES = {
    "sim_node": "kuka_sim.ros.sim_node:main",
    "perception_node": "perception_vae.ros.perception_node:main",
    "agent_node": "rl_agent.ros.agent_node:main",
    "arm_bridge_node": "arm_bridge.ros.arm_bridge_node:main",
    "bag_record": "cell_apps.bag.record:main",
    "bag_play": "cell_apps.bag.play:main",
}

setup(
    name=PACKAGE,
    version="0.3.0",
    packages=find_packages(include=[name for top in TOP_LEVEL for name in (top, f"{top}.*")]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", ["launch/visual_loop.launch.py"]),
    ],
    # bundled policies / VAEs + cards, and the learners' settings
    package_data={"rl_agent": ["models/*/*", "hyperparams/*.yml"], "perception_vae": ["models/*/*"]},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="kuka_cell developers",
    maintainer_email="kuka-cell@example.com",
    description="ROS 2 Kuka IIWA cell: PyBullet simulator, VAE perception and PPO agent nodes.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": ["kuka-cell = cell_apps.cli:main"] + [f"{name} = {target}" for name, target in NODES.items()],
    },
)
