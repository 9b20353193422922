"""The closed-loop stage's resume state on disk: JSON and numpy arrays, never a pickle.

A run folder may come from someone else; loading a pickle from it would run whatever code it names. So the
state is one ``closed_loop.npz``, read with ``allow_pickle=False`` and written atomically (a kill leaves the
last generation's state whole): every parameter vector as an array, and beside them ``meta``, the JSON of
the history, the bookkeeping and the replay buffer's entries (``python -c "import numpy, json;
print(json.loads(bytes(numpy.load('closed_loop.npz')['meta'])))"`` reads it). What is not data is rebuilt
from data:

- the CMA-ES search is replayed from the candidates it asked for and the fitness it was told, generation by
  generation (``cmaes_asked``, ``cmaes_told``): ``ask`` draws from numpy's global generator seeded per
  generation, so the replayed search is the one that was interrupted;
- a replayed world is named by the generation that drew it and its index among that generation's fresh
  worlds (``training_flights`` is a pure function of the config and the generation).

A ``closed_loop.pkl`` of an older version is refused with the reason, never loaded.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from fnn_torch.io import atomic_write_bytes, jsonable

FORMAT = "fnn_torch.closed_loop/2"
STATE = "closed_loop.npz"
OLD_PICKLE = "closed_loop.pkl"


def new_state(n: int) -> dict:
    """The state of a stage before its first generation, for parameter vectors of length ``n``."""
    return {"format": FORMAT, "n": n, "generation": 0, "history": [], "validation": [], "steps": 0,
            "best": (-np.inf, np.zeros(n), 0), "best_averaged": False, "search": {"theta": np.zeros(n)},
            "replay": [], "validated": [], "pending": [], "cmaes_asked": [], "cmaes_told": []}


def save(out: Path, state: dict) -> None:
    """Write ``state`` to ``out/closed_loop.npz`` in one atomic write."""
    arrays = {"search_theta": np.asarray(state["search"]["theta"], dtype=float),
              "best_theta": np.asarray(state["best"][1], dtype=float),
              "validated_theta": _stack([t for _, t, _ in state["validated"]], state["n"]),
              "pending_theta": _stack([t for _, t, _ in state["pending"]], state["n"])}
    for g, (asked, told) in enumerate(zip(state["cmaes_asked"], state["cmaes_told"], strict=True)):
        arrays[f"cmaes_asked_{g}"], arrays[f"cmaes_told_{g}"] = np.asarray(asked), np.asarray(told)
    best_score, _, best_generation = state["best"]
    meta = {"format": FORMAT, "n": state["n"], "generation": state["generation"], "steps": state["steps"],
            "history": state["history"], "validation": state["validation"], "val_start": state.get("val_start"),
            "val_start_flights": state.get("val_start_flights"),
            "best_score": float(best_score) if np.isfinite(best_score) else None,
            "best_generation": int(best_generation), "best_averaged": bool(state["best_averaged"]),
            "validated": [[int(g), bool(safe)] for g, _, safe in state["validated"]],
            "pending": [[int(g), bool(averaged)] for g, _, averaged in state["pending"]],
            "cmaes_generations": len(state["cmaes_asked"]),
            "replay": [{k: e[k] for k in ("born", "index", "lagged", "hardness", "flown")} for e in state["replay"]]}
    text = json.dumps(meta, sort_keys=True, default=jsonable).encode()
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(text, dtype=np.uint8), **arrays)
    atomic_write_bytes(out / STATE, buf.getvalue())


def load(out: Path, n: int | None = None, world=None) -> dict | None:
    """The state in ``out`` (None if there is none) for parameter vectors of length ``n`` (None: any).

    ``world(born, index)`` rebuilds a replayed world (the ``index``-th fresh world of generation ``born``); the
    CMA-ES search is left as its record (``cmaes_asked`` and ``cmaes_told``) for the caller to replay.
    """
    if (out / OLD_PICKLE).exists():
        raise ValueError(f"{out / OLD_PICKLE} is a closed-loop state of an older version, stored as a pickle; it "
                         "is never loaded (a pickle can run code). Start the run again, or remove the file to "
                         "start its closed-loop stage from the beginning")
    path = out / STATE
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(bytes(arrays.pop("meta")))
    except (zipfile.BadZipFile, OSError, EOFError, KeyError, ValueError) as err:
        raise ValueError(f"{path} is corrupt ({err}); remove it to start the closed-loop stage again") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or n not in (None, meta.get("n")):
        raise ValueError(f"{path} is not the closed-loop state of this run (format {FORMAT}, {n} parameters)")
    best = meta["best_score"]
    state = {"format": FORMAT, "n": meta["n"], "generation": meta["generation"], "steps": meta["steps"],
             "history": meta["history"], "validation": meta["validation"],
             "best": (-np.inf if best is None else best, arrays["best_theta"], meta["best_generation"]),
             "best_averaged": meta["best_averaged"], "search": {"theta": arrays["search_theta"]},
             "validated": [(g, t, safe) for (g, safe), t in zip(meta["validated"], arrays["validated_theta"],
                                                               strict=True)],
             "pending": [(g, t, averaged) for (g, averaged), t in zip(meta["pending"], arrays["pending_theta"],
                                                                     strict=True)],
             "cmaes_asked": [arrays[f"cmaes_asked_{g}"] for g in range(meta["cmaes_generations"])],
             "cmaes_told": [arrays[f"cmaes_told_{g}"] for g in range(meta["cmaes_generations"])],
             "replay": [{**e, "scenario": world(e["born"], e["index"])} if world is not None else dict(e)
                        for e in meta["replay"]]}
    if meta.get("val_start") is not None:
        state["val_start"] = tuple(meta["val_start"])
    if meta.get("val_start_flights") is not None:
        state["val_start_flights"] = meta["val_start_flights"]
    return state


def _stack(thetas: list, n: int) -> np.ndarray:
    return np.array(thetas, dtype=float).reshape(len(thetas), n)
