"""occ-cosim: a SUMO co-simulation of an autonomous car at an occluded pedestrian crosswalk."""

import importlib.abc
import importlib.util
import sys
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("occ-cosim")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

# The Gymnasium environment, registered as Gymnasium's environment packages do (highway-env): after
# `import occ_cosim`, gymnasium.make("occ_cosim/Crosswalk-v0", ...) builds it (docs/gym.md). Registered by name,
# so that importing the package imports no more of it than the module asked for; and only once gymnasium itself is
# imported, so that a process that never uses it (a run, a batch worker, the CLI) does not pay its 0.2 s import.
GYM_ENV_ID = "occ_cosim/Crosswalk-v0"


def _register_gym_env() -> None:
    import gymnasium

    if GYM_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=GYM_ENV_ID, entry_point="occ_cosim.sim.gym_env:CrosswalkEnv")


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """An import hook: finds gymnasium as the other finders do and registers the environment once its module has
    run, then removes itself (a lookup that does not import, such as ``importlib.util.find_spec``, leaves it in
    place)."""

    is_occ_cosim_gym_hook = True  # found by name after a reload of this module
    _looking = False

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium" or self._looking:
            return None
        self._looking = True  # the lookup below asks every finder again, this one too
        try:
            spec = importlib.util.find_spec(name)
        finally:
            self._looking = False
        if spec is None or spec.loader is None:
            return spec
        exec_module, hook = spec.loader.exec_module, self

        def exec_and_register(module) -> None:
            exec_module(module)
            if hook in sys.meta_path:
                sys.meta_path.remove(hook)
            _register_gym_env()

        spec.loader.exec_module = exec_and_register
        return spec


if "gymnasium" in sys.modules:
    _register_gym_env()
elif not any(getattr(f, "is_occ_cosim_gym_hook", False) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
