import numpy as np
import pytest

from occ_cosim.core.geometry import PathFrame
from occ_cosim.world.roadmap import RoadMap
from occ_cosim.world.site import default_map


@pytest.fixture(scope="session")
def frame() -> PathFrame:
    return default_map().frame


@pytest.fixture(scope="session")
def roadmap() -> RoadMap:
    return default_map()


def path_centers(frame, footprints, ident):
    """(s, l) of one actor's footprint centre."""
    k = footprints.ids.index(ident)
    s, l = frame.to_path(footprints.center_e_m[k], footprints.center_n_m[k])
    return np.array([s, l])
