import os
from pathlib import Path

import pytest

# offscreen rendering (video and report tests), chosen before MuJoCo is first imported, as the CLI does
os.environ.setdefault("MUJOCO_GL", "egl")

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def falisse_cache():
    """The dataset cache with falisse2019 (CI points GAITPREDICT_DATA at ../shared/data)."""
    from gaitpredict.data import registry

    root = Path(os.environ["GAITPREDICT_DATA"]) if os.environ.get("GAITPREDICT_DATA") else SHARED_DATA
    if not all(registry.is_cached("falisse2019", f.name, root=root) for f in registry.dataset("falisse2019").files):
        pytest.skip(f"falisse2019 not in the cache {root} (run: gaitpredict data fetch falisse2019)")
    os.environ["GAITPREDICT_DATA"] = str(root)
    return root


@pytest.fixture(scope="session")
def falisse_cycles(falisse_cache):
    from gaitpredict.data.preprocess import falisse_cycles

    return falisse_cycles()


@pytest.fixture(scope="session")
def library():
    from gaitpredict.curves.curveset import default_library

    return default_library()


def write_zero_policy(path) -> str:
    """A policy that always outputs zero correction (open loop), of the simulator's input size."""
    import numpy as np

    from gaitpredict.policy.mlp import NumpyPolicy
    from gaitpredict.sim.simulator import Simulator

    n = Simulator().obs_size
    NumpyPolicy(np.zeros(n), np.ones(n), (np.zeros((n, 4)), np.zeros((4, 23))), (np.zeros(4), np.zeros(23)),
                {"note": "open loop"}).save(path)
    return str(path)


def assert_same_fields(back, orig) -> None:
    """Every dataclass field of ``back`` equals ``orig``'s, with its type (arrays: shape, dtype, bits)."""
    import dataclasses

    import numpy as np

    for f in dataclasses.fields(orig):
        a, b = getattr(orig, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            assert b.shape == a.shape and b.dtype == a.dtype, f.name
            np.testing.assert_array_equal(b, a, err_msg=f.name)
        else:
            assert type(b) is type(a) and b == a, f.name
