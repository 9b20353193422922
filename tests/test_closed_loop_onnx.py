"""The paper's qualitative results, flown through the ONNX path exactly as another program would fly them,
by the controller that ``python train.py`` ships (its default run, ``conftest.default_run``): the file alone,
its own sonar hold and trap escape inside it, as the README embeds it; and that controller is trained, not the
expert rules."""

import json

import numpy as np
import pytest

from fnn_torch.runtime import OnnxController
from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import paper, suite

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained(default_run):
    """The shipped controller.onnx of the default run: the whole controller in the file (its 2-period sonar hold,
    as it was trained, and its trap escape, as the main job's evaluation flies it), fed no velocity over ground
    (as it was trained). Not behind a second, numpy hold: a stateful file holds its own."""
    return OnnxController.load(default_run / "controller.onnx", velocity=False)


@pytest.fixture(scope="module")
def expert(default_run):
    return OnnxController.load(default_run / "expert.onnx", velocity=False)


@pytest.fixture(scope="module")
def planes(trained):
    return run_episodes([paper("horizontal"), paper("vertical")], trained)


def test_goal_reached_without_collision_in_both_planes(planes):
    assert planes.metrics["reached"].all() and not planes.metrics["collided"].any()
    assert (planes.metrics["min_clearance_m"] > 1.0).all()


@pytest.fixture(scope="module")
def expert_planes(expert):
    return run_episodes([paper("horizontal"), paper("vertical")], expert)


def test_avoidance_begins_when_the_obstacle_enters_sonar_range(planes, expert_planes):
    """The obstacle face is 200 m ahead: nothing is seen and no avoidance is done until it is within D. The
    shipped controller, like the expert rules (the paper's), pursues the goal straight ahead until then: every
    command below 1 deg and the goal held within 1 deg of the course (in open water it commands exactly what
    the rules command: ``closed_loop.exact_open_water``)."""
    for batch in (planes, expert_planes):
        assert (batch.metrics["avoidance_start_m"] > 40.0).all()
        for i in range(2):  # the horizontal and the vertical plane
            first = int(np.argmax(batch.sonar[:, i].min(axis=1) < 50.0))
            assert first > 30  # 200 m at up to 4 m/s
            assert np.abs(batch.command[:first, i, :2]).max() < 1.0
            assert np.abs(batch.target_angle[:first, i]).max() < 1.0


def test_speed_drops_near_the_obstacle_and_returns_to_maximum(planes, expert_planes):
    """The paper's Figs. 8-11: V falls near the obstacle and returns to the top speed of 4 m/s after it. The
    expert rules slow at least to FS (3 m/s: an obstacle ahead, outside S_c); the shipped controller slows
    too, though less: the closed-loop stage trades some of that slowing for time to the goal."""
    for batch, slowest in ((expert_planes, 3.0), (planes, 3.5)):
        for i in range(2):
            n = batch.n_steps[i]
            v = batch.speed[: n + 1, i]
            near = batch.clearance[: n + 1, i] < 20.0
            assert v[near].min() < slowest
            assert v[-10:].min() > 0.95 * 4.0  # back to (almost) the top speed after it


def test_heading_and_pitch_return_towards_the_target(planes, expert_planes):
    """Turned well away, then back to the goal: within 5 deg at the end, for the shipped controller as for the
    expert rules."""
    for batch in (planes, expert_planes):
        h = batch.target_angle[: batch.n_steps[0], 0, 0]  # T_H in the horizontal plane
        p = batch.target_angle[: batch.n_steps[1], 1, 1]  # T_V in the vertical plane
        assert np.abs(h).max() > 30.0 and np.abs(h[-5:]).max() < 5.0
        assert np.abs(p).max() > 10.0 and np.abs(p[-5:]).max() < 5.0


def test_trained_controller_beats_the_potential_field_on_the_suite(trained):
    scenarios = suite()
    ours = run_episodes(scenarios, trained).metrics
    apf = run_episodes(scenarios, PotentialField()).metrics
    assert ours["reached"].mean() > apf["reached"].mean()
    assert ours["collided"].mean() < apf["collided"].mean()


def test_the_default_run_ships_trained_networks_not_the_expert_rules(default_run, trained, expert):
    """The default config trains in closed loop; a run that ships the untrained expert rules fails here,
    by its own record and by what it flies."""
    result = json.loads((default_run / "result.json").read_text())
    shipped = result["selection"]["networks"]
    assert any(v != "expert" for v in shipped.values()), shipped
    scenarios = suite()
    ours, theirs = run_episodes(scenarios, trained), run_episodes(scenarios, expert)
    assert not np.array_equal(ours.command, theirs.command)
    # and it flies the suite at least as well as the rules it started from
    assert ours.metrics["reached"].sum() >= theirs.metrics["reached"].sum()
    assert ours.metrics["collided"].sum() <= theirs.metrics["collided"].sum()
