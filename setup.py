"""ament_python package ``kuka_cell``: builds with colcon on a full ROS 2 install, or
``pip install -e .`` into the project's environment (scripts/setup.sh)."""
from setuptools import find_packages, setup

PACKAGE = "kuka_cell"
NODES = {
    "sim_node": "kuka_cell.sim.sim_node:main",
    "perception_node": "kuka_cell.perception.perception_node:main",
    "agent_node": "kuka_cell.agent.agent_node:main",
    "arm_bridge_node": "kuka_cell.arm.arm_bridge_node:main",
    "bag_record": "kuka_cell.apps.bag.record:main",
    "bag_play": "kuka_cell.apps.bag.play:main",
}

setup(
    name=PACKAGE,
    version="0.2.0",
    packages=find_packages(include=["kuka_cell", "kuka_cell.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", ["launch/visual_loop.launch.py"]),
    ],
    package_data={"kuka_cell.agent": ["models/*/*"], "kuka_cell.perception": ["models/*/*"]},  # bundled policies / VAEs + cards
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="kuka_cell developers",
    maintainer_email="kuka-cell@example.com",
    description="ROS 2 Kuka IIWA cell: PyBullet simulator, VAE perception and PPO agent nodes.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": ["kuka-cell = kuka_cell.apps.cli:main"] + [f"{name} = {target}" for name, target in NODES.items()],
    },
)
