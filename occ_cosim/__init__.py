"""occ-cosim: a SUMO co-simulation of an autonomous car at an occluded pedestrian crosswalk."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("occ-cosim")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

# The Gymnasium environment, registered on import as Gymnasium's packages do (highway-env): after `import occ_cosim`,
# gymnasium.make("occ_cosim/Crosswalk-v0", ...) builds it (occ_cosim/gym_env.py, docs/gym.md).
from occ_cosim.gym_env import register as _register_gym_env  # noqa: E402

_register_gym_env()
