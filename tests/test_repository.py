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


# the rooms and what each may import from the package: imports flow one way (sim and runtime at the bottom)
BELOW = {
    "sim": {"sim", "contract", "spec"},
    "runtime": {"runtime", "contract", "spec"},
    "models": {"models", "contract", "spec", "rules"},
    "rules": {"rules"},
}


@pytest.mark.parametrize("room", sorted(BELOW))
def test_imports_flow_downward(room):
    """Every ``fnn_torch`` import in the room (module level or inside a function) names an allowed room."""
    import ast

    wrong = []
    for path in sorted((ROOT / "fnn_torch" / room).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            for name in names:
                parts = name.split(".")
                if parts[0] == "fnn_torch":
                    target = parts[1] if len(parts) > 1 else (node.names[0].name if isinstance(node, ast.ImportFrom)
                                                                else "")
                    if target not in BELOW[room]:
                        wrong.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {name}")
    assert not wrong, wrong
