from setuptools import find_packages, setup

PACKAGE = "ballplate_live"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        # config/ links to the repository root config/: the layout sits with the
        # other shipped files, and the installed copy is share/<pkg>/layouts/.
        (f"share/{PACKAGE}/layouts", ["config/foxglove/ballplate.json"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ballplate maintainers",
    maintainer_email="maintainers@ballplate.dev",
    description=PACKAGE,
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "live = ballplate_live.live_node:main",
        ],
    },
)
