"""Every Python example of the README runs as written, from the repository's root with ``../shared`` beside it."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_the_readme_has_its_examples():
    assert len(BLOCKS) == 3  # the library, a batch on Dask, the media presets


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index, tmp_path, mitsuba):
    # a root of its own beside ../shared, so that what an example writes (batch-out/) lands in tmp_path
    root = tmp_path / "repo"
    root.mkdir()
    (tmp_path / "shared").symlink_to(mitsuba.parents[1], target_is_directory=True)
    script = root / "example.py"
    script.write_text(BLOCKS[index])
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    done = subprocess.run([sys.executable, str(script)], cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    if "fit_report" in BLOCKS[index]:
        assert "1/mm" in done.stdout and "[[Fit Statistics]]" in done.stdout
    if "batch(" in BLOCKS[index]:
        assert (root / "batch-out" / "results.csv").is_file() and "milk-b" in done.stdout
