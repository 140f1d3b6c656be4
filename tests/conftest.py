import os

import matplotlib
import numpy as np
import pytest

matplotlib.use("agg")


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


@pytest.fixture(autouse=True)
def _strict_floats():
    # numerical mistakes should fail loudly; code that expects them uses np.errstate
    old = np.seterr(all="raise", under="ignore")
    yield
    np.seterr(**old)


def pytest_collection_modifyitems(config, items):
    if os.environ.get("SILO_SKIP_DEM") == "1":
        skip = pytest.mark.skip(reason="SILO_SKIP_DEM=1")
        for item in items:
            if "dem" in item.keywords:
                item.add_marker(skip)
