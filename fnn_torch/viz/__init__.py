"""Figures (matplotlib, imported lazily): trajectories, and later learning curves, MFs, control surfaces."""


def require_matplotlib():
    """Import matplotlib with a headless backend, or fail with an install hint."""
    try:
        import matplotlib
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('figures need matplotlib: pip install "fnn_torch[plot]"') from err
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
