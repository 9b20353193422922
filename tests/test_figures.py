"""The figures say what they show: one colour scale for H and P, a legend for both trajectory panels with the
end markers, a note where a projection puts every line on one, the generation that ships, and a learning
curve's axis that names DAgger rounds only when there are some."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plot functions would save, kept open here instead."""
    import matplotlib

    matplotlib.use("Agg")
    from fnn_torch.viz import learning, paper, trajectories

    figures = []

    def keep(fig, path):
        figures.append(fig)
        return path

    for module in (learning, paper, trajectories):
        monkeypatch.setattr(module, "save_figure", keep)
    yield figures
    import matplotlib.pyplot as plt

    plt.close("all")


def test_h_and_p_share_one_colour_scale(drawn, tmp_path):
    from fnn_torch.viz.paper import plot_control_surfaces

    def controller(sonar, target, speed):  # H up to 10 deg, P only up to 2 deg
        return np.stack([target[:, 0] / 9.0, target[:, 1] / 45.0, sonar[:, 2] / 12.5], axis=1)

    plot_control_surfaces(controller, tmp_path / "cs.png")
    h, p, v = (ax.images[0].get_clim() for ax in drawn[0].axes[:3])
    assert h == p == pytest.approx((-10.0, 10.0)) and v[0] == 0.0


def test_trajectories_share_one_legend_with_each_end_marker_and_say_when_lines_coincide(drawn, tmp_path):
    from fnn_torch.sim.controllers import StraightToGoal
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import make_scenarios
    from fnn_torch.viz.trajectories import plot_trajectories

    scenarios = make_scenarios("paper_vertical")
    plot_trajectories({"straight": run_episodes(scenarios, StraightToGoal())}, 0, tmp_path / "t.png")
    fig = drawn[0]
    assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    handles = {t.get_text(): h for t, h in zip(fig.legends[0].get_texts(), fig.legends[0].legend_handles,
                                               strict=True)}
    assert handles["straight: collision"].get_marker() == "X"  # the end marker, as drawn at the end
    notes = [t.get_text() for t in fig.axes[0].texts]  # flown straight: on one line in both projections
    assert notes == ["every trajectory on y = 250 m: the lines lie on top of each other"]
    assert [t.get_text() for t in fig.axes[1].texts] == ["every trajectory on z = 200 m: the lines lie on top of "
                                                          "each other"]


def test_the_closed_loop_figure_rings_the_generation_that_ships(drawn, tmp_path):
    from fnn_torch.viz.learning import plot_closed_loop

    history = [{"generation": g, "train_estimate": 0.1 * g, "train_start": 0.0, "vehicle_steps": 100}
               for g in range(1, 11)]
    validation = [{"generation": g, "val_score": 0.3 + 0.01 * g, "val_start": 0.3} for g in (0, 5, 10)]
    plot_closed_loop(history, validation, tmp_path / "cl.png", chosen=5)
    for ax in drawn[0].axes:
        assert "ships: generation 5" in [t.get_text() for t in ax.get_legend().get_texts()]
    plot_closed_loop(history, validation, tmp_path / "cl.png")
    assert not [t for ax in drawn[1].axes for t in ax.get_legend().get_texts() if "ships" in t.get_text()]


@pytest.mark.parametrize(("rounds", "label"), [(1, "epoch"), (2, "epoch (2 DAgger rounds, separated)")])
def test_the_learning_curves_name_dagger_rounds_only_when_there_are_some(drawn, tmp_path, rounds, label):
    from fnn_torch.viz.learning import plot_learning_curves

    rows = [{"round": r, "network": "heading", "epoch": e, "train_loss": 1.0 / e, "val_loss": 1.2 / e}
            for r in range(rounds) for e in range(1, 4)]
    plot_learning_curves(rows, tmp_path / "lc.png")
    assert drawn[0].axes[0].get_xlabel() == label
