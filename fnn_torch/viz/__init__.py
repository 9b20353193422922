"""Figures (matplotlib, imported lazily): trajectories, time series, control surfaces, learning curves.

Every figure draws a controller in the same colour (``style``), and the shipped one (``trained`` or
``controller``) last, on top of the others.
"""

COLOURS = {"trained": "tab:red", "controller": "tab:red", "expert": "tab:blue", "teacher": "tab:green",
           "apf": "tab:orange", "straight": "0.45"}
SHIPPED = ("trained", "controller")
OUTCOME_MARKERS = {"goal": "o", "collision": "X", "timeout": "s"}


def require_matplotlib():
    """Import matplotlib with a headless backend, or fail with an install hint."""
    try:
        import matplotlib
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('figures need matplotlib: pip install "fnn_torch[plot]"') from err
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def style(name: str, k: int = 0) -> dict:
    """Line keywords for controller ``name`` (the ``k``-th of a figure): its fixed colour; the shipped one on top."""
    shipped = name in SHIPPED
    return {"color": COLOURS.get(name, f"C{4 + k % 6}"), "zorder": 5 if shipped else 3, "lw": 1.6 if shipped else 0.9}


def drawing_order(names) -> list:
    """``names`` with the shipped controller last, so it is drawn on top."""
    names = list(names)
    return [n for n in names if n not in SHIPPED] + [n for n in names if n in SHIPPED]

