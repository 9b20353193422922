"""Datasets on disk: ``data/<config hash>/samples.npz`` with a ``manifest.json``, reused for the same config."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fnn_torch.io import atomic_write_bytes, atomic_write_json

FIELDS = {"sonar": 5, "target_angle": 2, "speed": 1, "command": 3}
INDEX_FIELDS = ("episode", "plane")
FORMAT = "fnn_torch.samples/1"


@dataclass
class Dataset:
    """Samples as arrays: sonar (S, 5) m, target_angle (S, 2) deg, speed (S, 1) m/s, command (S, 3)."""

    sonar: np.ndarray
    target_angle: np.ndarray
    speed: np.ndarray
    command: np.ndarray
    episode: np.ndarray  # (S,) which rollout a sample came from (for splits that keep rollouts whole)
    plane: np.ndarray  # (S,) plane of motion of that rollout (index into fnn_torch.sim.vehicle.PLANES)

    def __post_init__(self) -> None:
        n = len(self.sonar)
        for name, width in FIELDS.items():
            a = getattr(self, name)
            if a.ndim != 2 or a.shape != (n, width):
                raise ValueError(f"Dataset: {name} must have shape ({n}, {width}), got {a.shape}")
        for name in INDEX_FIELDS:
            if getattr(self, name).shape != (n,):
                raise ValueError(f"Dataset: {name} must have shape ({n},), got {getattr(self, name).shape}")
        if n == 0:
            raise ValueError("Dataset: no samples")
        if not all(np.isfinite(getattr(self, k)).all() for k in ("target_angle", "speed", "command")):
            raise ValueError("Dataset: target_angle, speed and command must be finite")

    def __len__(self) -> int:
        return len(self.sonar)

    @classmethod
    def from_arrays(cls, arrays: dict) -> Dataset:
        return cls(**{k: np.asarray(arrays[k], dtype=np.int64 if k in INDEX_FIELDS else np.float64)
                      for k in (*FIELDS, *INDEX_FIELDS)})

    def concat(self, other: Dataset) -> Dataset:
        shift = int(self.episode.max()) + 1
        return Dataset(*(np.concatenate([getattr(self, k), getattr(other, k) + (shift if k == "episode" else 0)])
                         for k in (*FIELDS, *INDEX_FIELDS)))

    def save(self, path: str | Path) -> str:
        """Write an .npz atomically; returns its sha256."""
        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: getattr(self, k) for k in (*FIELDS, *INDEX_FIELDS)})
        data = buf.getvalue()
        atomic_write_bytes(path, data)
        return hashlib.sha256(data).hexdigest()

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read an .npz written by ``save``; a missing, empty or corrupt file is a clear error."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"dataset file not found: {path}")
        with open(path, "rb") as f:
            is_zip = f.read(4) == b"PK\x03\x04"  # an .npz is a zip; anything else (text, a pickle) is not ours
        if not is_zip:
            raise ValueError(f"dataset {path} is empty or corrupt (not an .npz archive); delete it to regenerate")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as err:
            raise ValueError(f"dataset {path} is empty or corrupt ({err}); delete it to regenerate") from None
        missing = [k for k in (*FIELDS, *INDEX_FIELDS) if k not in arrays]
        if missing:
            raise ValueError(f"dataset {path} is missing array(s) {missing}")
        return cls.from_arrays(arrays)


def config_hash(spec: dict) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:12]


def load_or_generate(spec: dict, make, root: str | Path = "data", log=print) -> tuple[Dataset, Path]:
    """The dataset for ``spec`` (a JSON-able description of generator, vehicle and sonar configs).

    Reused from ``root/<hash>/`` when its manifest matches ``spec`` and the file's hash checks out;
    otherwise ``make()`` (returning arrays) is called and the result written with its manifest. An
    existing folder whose file is corrupt is never overwritten silently: that is an error to resolve.
    """
    folder = Path(root) / f"typical-{config_hash(spec)}"
    manifest_path, samples = folder / "manifest.json", folder / "samples.npz"
    if manifest_path.is_file():
        try:
            manifest = json.loads(manifest_path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{manifest_path} is corrupt ({err}); delete {folder} to regenerate it") from None
        if manifest.get("spec") != json.loads(json.dumps(spec, default=str)):
            raise ValueError(f"{manifest_path} describes another config (hash collision?); move the folder away")
        digest = hashlib.sha256(samples.read_bytes()).hexdigest() if samples.is_file() else None
        if digest != manifest.get("sha256"):
            raise ValueError(f"dataset {samples} does not match its manifest (missing, truncated or edited); "
                             f"delete {folder} to regenerate it")
        log(f"data: reusing {samples} ({manifest['counts']['samples']} samples)")
        return Dataset.load(samples), folder
    ds = Dataset.from_arrays(make())
    digest = ds.save(samples)
    atomic_write_json(manifest_path, {
        "format": FORMAT, "spec": spec, "sha256": digest,
        "counts": {"samples": len(ds), "episodes": int(ds.episode.max()) + 1},
    })
    log(f"data: wrote {samples} ({len(ds)} samples)")
    return ds, folder
