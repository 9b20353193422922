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
    "sim": {"sim", "contract", "spec", "hull", "checks", "track"},
    "runtime": {"runtime", "contract", "spec", "hull", "checks", "track"},
    "models": {"models", "contract", "spec", "hull", "rules", "checks"},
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


def _provenance_rows() -> list[list[str]]:
    text = (ROOT / "docs" / "paper.md").read_text()
    section = text.split("## Where each value comes from", 1)[1].split("\n#", 1)[0]
    return [[c.strip() for c in line.strip("|").split("|")] for line in section.splitlines()
            if line.startswith("| `")]


def test_the_provenance_table_states_the_configs_defaults():
    """Every row of docs/paper.md that names a config key gives that key's default, and every key of the vehicle and
    the sonar geometry has a row, so an assumption cannot change without the table saying so."""
    import yaml

    rows = {r[0].strip("`"): r for r in _provenance_rows() if r[0].count("`") == 2 and "." in r[0]}
    for key, (_, value, source) in rows.items():
        group, name = key.split(".")
        option = "kinematic" if group == "vehicle" else "default"
        default = yaml.safe_load((ROOT / "configs" / group / f"{option}.yaml").read_text())[name]
        assert yaml.safe_load(value) == default, key  # numbers, and true / false
        assert source.startswith(("paper", "assumed")), key
    vehicle = yaml.safe_load((ROOT / "configs" / "vehicle" / "kinematic.yaml").read_text())
    assert {f"vehicle.{k}" for k in vehicle} <= set(rows)
    assert {"sonar.range_m", "sonar.side_angle_deg", "sonar.altimeter_range_m"} <= set(rows)


def test_paper_is_said_only_of_what_the_paper_states():
    """The claims the provenance review found untrue stay gone: no "paper's" vehicle, sonar or output levels."""
    said = {p: p.read_text() for d in ("fnn_torch", "configs", "tests") for p in (ROOT / d).rglob("*")
            if p.suffix in (".py", ".yaml") and p.name != "test_repository.py"}
    for phrase in ("The paper's vehicle", "The paper's sonar", "levels_are_the_papers", "params_are_the_papers",
                   "the paper's offline training"):
        assert not [p for p, t in said.items() if phrase in t], phrase


def test_one_wording_for_every_config_check():
    """``fnn_torch.checks``: the class, the field, what was expected and what came; booleans are no numbers."""
    from dataclasses import dataclass

    from fnn_torch import checks

    @dataclass
    class Cfg:
        rate: object = 1.0
        count: object = 2

    for check, value, want in ((checks.positive, 0.0, "a finite number > 0, got 0.0"),
                               (checks.positive, float("inf"), "a finite number > 0, got inf"),
                               (checks.positive, True, "a finite number > 0, got True"),
                               (checks.non_negative, -1, "a finite number >= 0, got -1"),
                               (checks.probability, 1.5, "a probability in [0, 1], got 1.5"),
                               (checks.finite, "x", "a finite number, got 'x'")):
        with pytest.raises(ValueError, match=re_escape(f"Cfg.rate must be {want}")):
            check(Cfg(rate=value), "rate")
    with pytest.raises(ValueError, match=re_escape("Cfg.count must be an int >= 1, got 2.0")):
        checks.integer(Cfg(count=2.0), "count")
    with pytest.raises(ValueError, match=re_escape("Cfg.count must be None or an int >= 3, got 2")):
        checks.integer(Cfg(), "count", low=3, none=True)
    checks.integer(Cfg(count=None), "count", none=True)
    checks.positive(Cfg(), "rate", "count")


def re_escape(text: str) -> str:
    import re

    return re.escape(text)
