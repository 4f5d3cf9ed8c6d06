from glob import glob

from setuptools import find_packages, setup

package_name = "sph_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/scenes", glob("config/scenes/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/rviz", glob("rviz/*.rviz")),
    ],
    package_data={package_name: ["data/*.csv"]},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="sph_ros maintainers",
    maintainer_email="maintainers@sph-ros.org",
    description="Water in a tank simulated with SPH, as a ROS 2 node",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "simulate = sph_ros.simulate:main",
            "bench = sph_ros.bench:main",
            "tank = sph_ros.ros:tank_main",
            "node_bench = sph_ros.ros.node_bench:main",
            "replay = sph_ros.recording.replay:main",
            "recover = sph_ros.recording.bag:recover_main",
            "report = sph_ros.report:main",
        ],
    },
)
