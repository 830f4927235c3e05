"""occ-cosim: a SUMO co-simulation of an autonomous car at an occluded pedestrian crosswalk."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("occ-cosim")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
