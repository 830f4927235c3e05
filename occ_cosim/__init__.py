"""occ-cosim: a SUMO co-simulation of an autonomous car at an occluded pedestrian crosswalk."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("occ-cosim")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"


# The Gymnasium environment, registered on import as Gymnasium's environment packages do (highway-env): after
# `import occ_cosim`, gymnasium.make("occ_cosim/Crosswalk-v0", ...) builds it (docs/gym.md). Registered by name,
# so that importing the package imports no more of it than the module asked for.
def _register_gym_env() -> None:
    import gymnasium

    if "occ_cosim/Crosswalk-v0" not in gymnasium.registry:
        gymnasium.register(id="occ_cosim/Crosswalk-v0", entry_point="occ_cosim.sim.gym_env:CrosswalkEnv")


_register_gym_env()
