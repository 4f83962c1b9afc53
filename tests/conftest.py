import os
from pathlib import Path

if os.environ.get("PYTEST_XDIST_WORKER"):
    # two workers on two cores: one thread each for the compiled kernels and BLAS, or they oversubscribe
    # the cores (a worker's numba threads spinning against the other's made the suite slower than serial)
    for name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")

import pytest  # noqa: E402

from scatterscope import Geometry  # noqa: E402

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture
def tank():
    """The geometry of the Mitsuba captures: 80 x 60 px, lit along x = 0 for y in [10, 50]."""
    return Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0)


def skip_or_fail(reason):
    """Skip a check whose prerequisite is missing, saying why; under CI (``CI`` set) fail the run instead."""
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI is set: a check that cannot run is a failure)", pytrace=False)
    pytest.skip(reason)


@pytest.fixture
def mitsuba():
    folder = SHARED / "data" / "mitsuba"
    if not folder.is_dir():
        skip_or_fail(f"SHARED DATA MISSING: {folder} not found; these checks did not run")
    return folder


@pytest.fixture(scope="session")
def milk_analysis(tmp_path_factory):
    """A small noise-free milk (0.5 /mm, 0.8, 0.3; 32 x 24) simulated and analysed once per worker, for the report's
    and the viewer's tests (their group, ``xdist_group`` "milk", runs on one worker: ``--dist loadgroup``)."""
    from scatterscope.cli import main

    root = tmp_path_factory.mktemp("milk")
    assert main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "32x24",
                 "--no-noise", "--bits", "32", "--blur", "0", "--out", str(root / "cap")]) == 0
    assert main(["analyze", str(root / "cap"), "--out", str(root / "an")]) == 0
    return root / "an"


# The slowest tests first (about 20-90 s each on a CI worker, tests/*: --durations), so that two workers
# end together instead of one running a long group alone at the end (longest processing time first).
SLOW_FIRST = ("test_readme.py", "test_slab.py", "test_sine_analysis.py::test_analyze", "test_cli.py::test_demo",
              "test_mitsuba_analysis.py", "test_options.py::test_one_thread", "test_analysis.py::test_a_preset",
              "test_batch.py", "test_analysis.py::test_intervals", "test_analysis.py::test_corrected_fit", "test_report.py",
              "test_viewer.py", "test_init.py", "test_dilution.py")


def pytest_collection_modifyitems(items):
    def rank(item):
        name = item.nodeid.split("/")[-1]
        return next((i for i, slow in enumerate(SLOW_FIRST) if name.startswith(slow)), len(SLOW_FIRST))

    items.sort(key=rank)  # stable: the rest keep their order
