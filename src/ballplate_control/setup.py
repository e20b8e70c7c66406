
from setuptools import find_packages, setup

PACKAGE = "ballplate_control"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ballplate maintainers",
    maintainer_email="maintainers@ballplate.dev",
    description="ballplate_control",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "reference = ballplate_control.reference_node:main",
            "controller = ballplate_control.controller_node:main",
        ],
    },
)
