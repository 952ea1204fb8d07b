"""ament_python package traj_gen.

Executables for ``ros2 run traj_gen EXE`` are small wrappers installed as data
into ``<prefix>/lib/traj_gen/``: that works the same under colcon (which reads
setup.cfg) and pip (which ignores it and would put console scripts in bin/).
"""

from setuptools import find_packages, setup

package_name = "traj_gen"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["config/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["traj_gen/config/traj_gen.yaml"]),
        ("lib/" + package_name, ["bin/node"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="nnmpc maintainers",
    maintainer_email="maintainers@nnmpc.invalid",
    description="Reference trajectories (R_d1..R_d3, hover, step, random excitation, circle and lemniscate speed sweeps) published as a horizon.",
    license="Apache-2.0",
)
