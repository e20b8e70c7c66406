from setuptools import find_packages, setup

PACKAGE = "ballplate_bag"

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
    description=PACKAGE,
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "record = ballplate_bag.bag_record:main",
            "inspect = ballplate_bag.bag_inspect:main",
            "play = ballplate_bag.bag_play:main",
        ],
    },
)
