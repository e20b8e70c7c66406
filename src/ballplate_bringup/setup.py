from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ballplate_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        # config/ links to the repository root config/, so README commands, tests and
        # the installed share/ballplate_bringup/config all read the same files.
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ballplate maintainers",
    maintainer_email="maintainers@ballplate.dev",
    description="ballplate_bringup",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "compose = ballplate_bringup.compose:main",
            "identify = ballplate_bringup.identify:main",
        ],
    },
)
