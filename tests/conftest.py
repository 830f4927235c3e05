import numpy as np
import pytest

from occ_cosim.geometry import PathFrame


@pytest.fixture(scope="session")
def frame() -> PathFrame:
    return PathFrame()


def path_centers(frame, footprints, ident):
    """(s, l) of one actor's footprint centre."""
    k = footprints.ids.index(ident)
    s, l = frame.to_path(footprints.center_e_m[k], footprints.center_n_m[k])
    return np.array([s, l])
