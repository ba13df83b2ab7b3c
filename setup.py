# Installs the Python package src/hdif for catkin (devel and install spaces). Do not run directly.
from catkin_pkg.python_setup import generate_distutils_setup
from setuptools import setup

setup(
    **generate_distutils_setup(
        packages=["hdif", "hdif.experiments", "hdif.learning", "hdif.online", "hdif.ros", "hdif.sim"],
        package_dir={"": "src"},
    )
)
