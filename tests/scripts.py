"""The project's entry scripts (train.py, export.py) as modules, to call their ``cli`` / ``main`` in-process."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str):
    """``ROOT/<name>.py`` as the module ``name`` (loaded once): Hydra names a job after its module."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]
