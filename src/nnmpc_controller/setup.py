"""ament_python package nnmpc_controller.

Executables for ``ros2 run nnmpc_controller EXE`` are small wrappers installed as data
into ``<prefix>/lib/nnmpc_controller/``: that works the same under colcon (which reads
setup.cfg) and pip (which ignores it and would put console scripts in bin/).
"""

from setuptools import find_packages, setup

package_name = "nnmpc_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    # the shipped neural ODE models (weights.pt + model.json per folder; a few hundred kB each)
    package_data={package_name: ["models/*/model.json", "models/*/weights.pt", "config/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        (
            "share/" + package_name + "/config",
            [
                "nnmpc_controller/config/nnmpc_controller.yaml",
                "nnmpc_controller/config/recorder.yaml",
                "nnmpc_controller/config/viz.yaml",
            ],
        ),
        ("lib/" + package_name, ["bin/composed", "bin/node", "bin/recorder", "bin/viz"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="nnmpc maintainers",
    maintainer_email="maintainers@nnmpc.invalid",
    description="Neural-ODE MPC and baseline controllers for the quadrotor, MCAP recorder and the nnmpc launcher.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "nnmpc = nnmpc_controller.tools.cli:main",
            "ros2 = nnmpc_controller.tools.ros2cli_compat:main",
        ],
    },
)
