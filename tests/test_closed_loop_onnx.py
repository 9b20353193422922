"""The paper's qualitative results, flown through the ONNX path exactly as another program would fly them."""

from pathlib import Path

import numpy as np
import pytest

from fnn_torch.runtime import OnnxController
from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import paper, suite
from fnn_torch.training.pipeline import TrainJob, run

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A short real training run (tiny data, a few epochs) and its exported controller.onnx."""
    import yaml

    from fnn_torch.data.typical import TypicalConfig
    from fnn_torch.training.closed_loop import ClosedLoopConfig
    from fnn_torch.training.fit import FitConfig

    out = tmp_path_factory.mktemp("run")
    rules = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/rule_base/expert.yaml").read_text())
    job = TrainJob(rule_base=rules, data=TypicalConfig(worlds_per_kind=1, vehicles_per_world=6, episode_time_s=50.0),
                   optim=FitConfig(epochs=3, batch_size=1024, lr_w=0.01, lr_c=0.002, lr_sigma=0.002),
                   select_closed_loop=False, plots=False, data_root=str(out / "data"),
                   closed_loop=ClosedLoopConfig(generations=2, popsize=4, worlds_per_kind=1, clutter_per_generation=1,
                                                passages_per_generation=0,
                                     val_every=2, val_draws=1, val_worlds_per_kind=1))
    run(job, out, log=lambda *_: None)
    return OnnxController.load(out / "controller.onnx")


@pytest.fixture(scope="module")
def planes(trained):
    return run_episodes([paper("horizontal"), paper("vertical")], trained)


def test_goal_reached_without_collision_in_both_planes(planes):
    assert planes.metrics["reached"].all() and not planes.metrics["collided"].any()
    assert (planes.metrics["min_clearance_m"] > 1.0).all()


def test_avoidance_begins_when_the_obstacle_enters_sonar_range(planes):
    # the obstacle face is 200 m ahead: nothing is seen, and nothing is done, until it is within D = 50 m
    assert (planes.metrics["avoidance_start_m"] > 40.0).all()
    for i in range(2):
        first = int(np.argmax(planes.sonar[:, i].min(axis=1) < 50.0))
        cmd = planes.command[:first, i]
        assert np.abs(cmd[:, :2]).max() < 1.0  # pursuit of a goal straight ahead before that


def test_speed_drops_near_the_obstacle_and_returns_to_maximum(planes):
    for i in range(2):
        n = planes.n_steps[i]
        v = planes.speed[: n + 1, i]
        near = planes.clearance[: n + 1, i] < 20.0
        assert v[near].min() < 3.0  # slowed down near the obstacle, at least to FS (3 m/s: obstacle ahead, outside S_c)
        assert v[-10:].min() > 0.95 * 4.0  # back to (almost) the top speed of 4 m/s after it


def test_heading_and_pitch_return_towards_the_target(planes):
    h = planes.target_angle[: planes.n_steps[0], 0, 0]  # T_H in the horizontal plane
    p = planes.target_angle[: planes.n_steps[1], 1, 1]  # T_V in the vertical plane
    assert np.abs(h).max() > 30.0 and np.abs(h[-5:]).max() < 5.0  # turned well away, then back to the goal
    assert np.abs(p).max() > 10.0 and np.abs(p[-5:]).max() < 5.0


def test_trained_controller_beats_the_potential_field_on_the_suite(trained):
    scenarios = suite()
    ours = run_episodes(scenarios, trained).metrics
    apf = run_episodes(scenarios, PotentialField()).metrics
    assert ours["reached"].mean() > apf["reached"].mean()
    assert ours["collided"].mean() < apf["collided"].mean()
