"""The repository holds sources, not generated output: no tracked file over 1 MB unless it is an image in docs/."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
LIMIT_BYTES = 1 << 20
IMAGES = (".png", ".jpg", ".jpeg", ".svg", ".gif")


def test_no_large_tracked_file_outside_docs_images():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    big = [f.decode() for f in files if f and (ROOT / f.decode()).is_file()
           and (ROOT / f.decode()).stat().st_size > LIMIT_BYTES]
    stray = [f for f in big if not (f.startswith("docs/") and f.lower().endswith(IMAGES))]
    assert not stray, f"tracked files over 1 MB that are not images under docs/: {stray} (generated? ignore them)"
