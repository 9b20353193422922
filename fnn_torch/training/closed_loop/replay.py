"""Hard-world replay: training worlds in which the search's own flights failed, flown again by later generations.

A generation's fresh worlds are drawn once and never seen again, so a world in which the estimate or part of
its population collides (a rare geometry: a goal just off the nose with an obstacle ahead, a climb at the
pitch limit) weighs on one generation's ranking and is gone. Replay keeps such worlds, each with its drawn
fault levels, current and latency (only the per-period fault draws are new in the generation that flies
it), and adds the ``replay_per_generation`` hardest of them to each generation's fresh worlds, until the
search's flights no longer fail in it or it has been flown ``replay_times`` times (a world no member can
pass stops costing flights). The buffer is a list of plain dicts; the stage's saved state names each world by
the generation that drew it and its index among that generation's fresh worlds (``born``, ``index``), so a
resumed stage rebuilds and replays the same worlds.
"""

from __future__ import annotations

import numpy as np

#: worlds kept waiting, per replayed slot: beyond this the least hard are dropped
BUFFER_PER_SLOT = 4


def pick(buffer: list[dict], k: int) -> list[dict]:
    """The ``k`` entries to fly: the hardest first (the largest share of failed flights), the newest on a tie."""
    order = sorted(range(len(buffer)), key=lambda i: (-buffer[i]["hardness"], -buffer[i]["born"]))
    return [buffer[i] for i in order[:k]]


def update(buffer: list[dict], picked: list[dict], fresh, fresh_lagged, failed, generation: int, k: int,
           times: int) -> list[dict]:
    """The buffer after a generation that flew the fresh worlds and then ``picked`` (in that order).

    ``failed`` (members, fresh + picked) says which of the search's flights (the estimate and its population,
    not the start) collided or missed the goal. A picked world stays while some of them still fail in it and
    it has been flown fewer than ``times`` times; a fresh world in which some fail joins with its share of
    failed flights as its hardness. The buffer keeps at most ``BUFFER_PER_SLOT * k`` entries, the hardest.
    """
    failed = np.asarray(failed, dtype=bool)
    if failed.ndim != 2 or failed.shape[1] != len(fresh) + len(picked):
        raise ValueError(f"replay.update: failed must be (members, {len(fresh) + len(picked)}), got {failed.shape}")
    share = failed.mean(axis=0)
    kept = [e for e in buffer if all(e is not p for p in picked)]
    for entry, h in zip(picked, share[len(fresh):], strict=True):
        flown = entry["flown"] + 1
        if h > 0 and flown < times:
            kept.append({**entry, "hardness": float(h), "flown": flown})
    for i, (s, lag, h) in enumerate(zip(fresh, fresh_lagged, share[:len(fresh)], strict=True)):
        if h > 0:
            kept.append({"scenario": s, "lagged": bool(lag), "hardness": float(h), "flown": 0, "born": generation,
                         "index": i})
    return pick(kept, BUFFER_PER_SLOT * k)
