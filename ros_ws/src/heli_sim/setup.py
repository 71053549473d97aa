from setuptools import find_packages, setup

package_name = "heli_sim"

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
    description="Quanser 3-DOF laboratory helicopter plant simulator for the mmtla suite.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "plant = heli_sim.plant_node:main",
        "heli-plant = heli_sim.plant_node:main",
        "plant_loop = heli_sim.plant_loop:main",
        "heli-plant-loop = heli_sim.plant_loop:main",
    ]},
)
