"""ament_python package quad_common: the code the simulator, traj_gen and the controller share (no executables)."""

from setuptools import find_packages, setup

package_name = "quad_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"quad_common": ["vehicles/*.yaml", "dds/*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="nnmpc maintainers",
    maintainer_email="maintainers@nnmpc.invalid",
    description="Shared by the simulator, trajectory generator and controller: the quadrotor dynamics function, "
    "vehicle parameters, state and horizon message conversions, rclpy helpers.",
    license="Apache-2.0",
)
