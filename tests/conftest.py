from pathlib import Path

import pytest

from scatterscope import Geometry

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture
def tank():
    """The geometry of the Mitsuba captures: 80 x 60 px, lit along x = 0 for y in [10, 50]."""
    return Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0)


@pytest.fixture
def mitsuba():
    folder = SHARED / "data" / "mitsuba"
    if not folder.is_dir():
        pytest.skip(f"SHARED DATA MISSING: {folder} not found; these checks did not run")
    return folder
