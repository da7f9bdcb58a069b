"""Shared fixtures: small synthetic shape pairs with known correspondences."""
import pytest

from modalmorph import synthetic


@pytest.fixture(scope="session")
def contour_pair():
    return synthetic.contour_pair(seed=1)


@pytest.fixture(scope="session")
def surface_pair():
    return synthetic.surface_pair(seed=1)
