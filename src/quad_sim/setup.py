"""ament_python package quad_sim.

Executables for ``ros2 run quad_sim EXE`` are small wrappers installed as data
into ``<prefix>/lib/quad_sim/``: that works the same under colcon (which reads
setup.cfg) and pip (which ignores it and would put console scripts in bin/).
"""

from setuptools import find_packages, setup

package_name = "quad_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["config/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["quad_sim/config/quad_sim.yaml"]),
        ("lib/" + package_name, ["bin/node"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="nnmpc maintainers",
    maintainer_email="maintainers@nnmpc.invalid",
    description="Quadrotor simulator: Newton-Euler dynamics with aerodynamic effects, RK4 at 1 kHz, /clock and odometry at 10 Hz.",
    license="Apache-2.0",
)
