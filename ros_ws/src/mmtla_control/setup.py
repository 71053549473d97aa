from glob import glob

from setuptools import find_packages, setup

package_name = "mmtla_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["scenarios/*.yaml", "campaigns/*.yaml", "py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/scenarios", glob(package_name + "/scenarios/*.yaml")),
        ("share/" + package_name + "/campaigns", glob(package_name + "/campaigns/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="mmtla maintainers",
    maintainer_email="maintainers@mmtla.invalid",
    description="Multiple-model two-level adaptive control (MMTLA) core, tools and nodes",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "mmtla-sim = mmtla_control.tools.sim_cli:main",
            "mmtla-tune = mmtla_control.tools.tune:main",
            "mmtla-experiment = mmtla_control.tools.experiment:main",
            "mmtla-score = mmtla_control.tools.score:main",
            "mmtla-replay = mmtla_control.tools.replay:main",
            "mmtla-start = mmtla_control.tools.start:main",
            # nodes: `ros2 run mmtla_control <name>` and the same as mmtla-<name> in a venv
            "ekf = mmtla_control.nodes.ekf_node:main",
            "estimator_bank = mmtla_control.nodes.bank_node:main",
            "second_level_weights = mmtla_control.nodes.weights_node:main",
            "controller = mmtla_control.nodes.controller_node:main",
            "ekf_controller = mmtla_control.nodes.ekf_controller:main",
            "mmtla-ekf = mmtla_control.nodes.ekf_node:main",
            "mmtla-bank = mmtla_control.nodes.bank_node:main",
            "mmtla-weights = mmtla_control.nodes.weights_node:main",
            "mmtla-controller = mmtla_control.nodes.controller_node:main",
            "mmtla-ekf-controller = mmtla_control.nodes.ekf_controller:main",
        ],
    },
)
