from setuptools import find_packages, setup

package_name = "trms_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="mmtla maintainers",
    maintainer_email="maintainers@mmtla.invalid",
    description="Twin Rotor MIMO System (TRMS) plant simulator for the mmtla suite.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "plant = trms_sim.plant_node:main",
        "trms-plant = trms_sim.plant_node:main",
        "plant_loop = trms_sim.plant_loop:main",
        "trms-plant-loop = trms_sim.plant_loop:main",
    ]},
)
