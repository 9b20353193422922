"""SonarHold: a lost echo is held (closed by the travel), never read as open water; NaN stays fail-safe."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fnn_torch.runtime import HeldController, SonarHold
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import Disturbance, Scenario
from fnn_torch.sim.world import Box, Environment

D = 50.0


def test_a_lost_echo_is_held_and_closed_by_the_travel_then_believed():
    hold = SonarHold(D, period_s=1.0, hold_periods=2)
    out = [hold(np.array([10.0, 20.0, D, D, D]), 2.0)]
    out.append(hold(np.array([D, 18.0, D, D, D]), 2.0))  # S1 lost: 10 - 2 x 1 s = 8
    out.append(hold(np.array([D, np.inf, D, D, D]), 3.0))  # S1 lost again: 8 - 3 = 5; S2 (+inf) lost: 18 - 3
    out.append(hold(np.array([D, D, D, D, D]), 3.0))  # S1 silent a third time: believed; S2 held once more
    out.append(hold(np.array([D, D, D, D, D]), 3.0))
    np.testing.assert_allclose(np.array(out)[:, :2], [[10, 20], [8, 18], [5, 15], [D, 12], [D, D]])
    np.testing.assert_array_equal(np.array(out)[:, 2:], D)  # never an echo: nothing is invented


def test_nan_passes_through_and_an_echo_after_a_hold_restarts_it():
    hold = SonarHold(D, period_s=1.0, hold_periods=1, stopped_periods=1)  # at rest as under way
    hold(np.array([10.0, 10.0, 10.0, 10.0, 10.0]), 0.0)
    out = hold(np.array([np.nan, D, 30.0, D, D]), 0.0)
    assert np.isnan(out[0])  # the controller reads NaN as an obstacle at 0 m: left to it
    np.testing.assert_allclose(out[1:], [10.0, 30.0, 10.0, 10.0])
    out = hold(np.array([D, D, D, 12.0, D]), 0.0)  # S1 after NaN: nothing held; S2, S5 held their one period
    np.testing.assert_allclose(out, [D, D, 30.0, 12.0, D])  # S3 lost for the first time: held


def test_a_nan_between_an_echo_and_a_silence_does_not_open_the_water():
    """echo 10 m, NaN, no return: the NaN goes to the controller as it is (0 m there), and the echo before it
    is still held after it, closed by two periods of travel; then the silence is believed."""
    seq = [10.0, np.nan, D, D]
    one, batch = SonarHold(D, 1.0, 2), SonarHold(D, 1.0, 2)
    for out in ([float(one(np.array([r, D, D, D, D]), 2.0)[0]) for r in seq],
                [float(batch(np.array([[r, D, D, D, D]]), 2.0)[0, 0]) for r in seq]):
        assert out[0] == 10.0 and np.isnan(out[1]) and out[2:] == [6.0, D]


def test_copies_and_pickles_of_a_held_controller_work():
    import copy
    import pickle

    held = HeldController(Recorder(), SonarHold(D, 1.0, 2))
    held(np.array([[10.0, D, D, D, D]]), np.zeros((1, 2)), np.array([[2.0]]))  # an echo, then copy
    for twin in (copy.deepcopy(held), pickle.loads(pickle.dumps(held))):
        assert twin.hold.hold_periods == 2 and twin.hold.range_m == D
        command = twin(np.array([[D, D, D, D, D]]), np.zeros((1, 2)), np.array([[2.0]]))  # the echo is lost
        np.testing.assert_allclose(command, [[0.0, 0.0, 2.0]])
        np.testing.assert_allclose(twin.controller.seen[-1], [[8.0, D, D, D, D]])  # the copy holds its state
    assert len(held.controller.seen) == 1  # the original was not touched by its copies


def test_with_confirm_a_single_glimpse_is_not_held():
    hold = SonarHold(D, period_s=1.0, hold_periods=2, confirm=2, stopped_periods=2)
    seq = [49.0, D, 30.0, 31.0, D, D, D]  # noise once (49), then an echo seen twice (30, 31), then lost
    out = [float(hold(np.array([r, D, D, D, D]), 0.0)[0]) for r in seq]
    assert out == [49.0, D, 30.0, 31.0, 31.0, 31.0, D]


def test_a_vehicle_at_rest_holds_its_echo_through_a_run_of_dropouts():
    """Stopped 2.5 m from a face (the stop envelope), three dropouts in a row are no open water: at a speed of at
    most stopped_mps an echo seen 3 periods in a row is held up to stopped_periods (10), and the eleventh silence
    is believed; under way the same run is believed after hold_periods (2); a single glimpse (a spurious echo) is
    held no longer at rest than under way; a hold that is off stays off at rest."""
    for path in ("one", "batch"):
        seen = {}
        for name, v, echoes, periods in (("rest", 0.2, 3, 2), ("moving", 0.5, 3, 2), ("glimpse", 0.2, 1, 2),
                                         ("off", 0.0, 3, 0)):
            hold, seen[name] = SonarHold(D, 1.0, periods), []
            for r in [2.5] * echoes + [D] * 11:
                x = np.array([D, D, r, D, D])
                out = hold(x, v)[2] if path == "one" else hold(x[None], np.array([v]))[0, 2]
                seen[name].append(float(out))
        assert seen["rest"] == pytest.approx([2.5] * 3 + [2.5 - 0.2 * k for k in range(1, 11)] + [D])
        assert seen["moving"] == pytest.approx([2.5] * 3 + [2.0, 1.5] + [D] * 9)
        assert seen["glimpse"] == pytest.approx([2.5, 2.3, 2.1] + [D] * 9)
        assert seen["off"] == [2.5] * 3 + [D] * 11
    assert (SonarHold(D, 1.0, 2).stopped_periods, SonarHold(D, 1.0, 12).stopped_periods) == (10, 12)


def test_at_rest_a_hold_bridges_the_run_of_an_echo_and_under_way_it_ends_it():
    """An echo with dropouts, as a stopped vehicle's sonar reads its face: echo, lost, echo, lost, lost, echo, then
    4 dropouts. At rest the holds bridge the run (its streak is 3 by the last echo), so the 4 dropouts are held;
    two echoes in one run are not enough; under way (1 m/s) each loss ends the run, as before the rest hold."""
    seq = [4.0, D, 4.0, D, D, 4.0, D, D, D, D]
    hold = SonarHold(D, 1.0, 2)
    assert [float(hold(np.array([D, D, D, D, r]), 0.0)[4]) for r in seq] == [4.0] * len(seq)
    assert hold._streak[4] == 3
    short = SonarHold(D, 1.0, 2)
    assert [float(short(np.array([D, D, D, D, r]), 0.0)[4]) for r in seq[3:]] == [D, D, 4.0, 4.0, 4.0, D, D]
    moving = SonarHold(D, 1.0, 2)
    for r in seq[:6]:
        moving(np.array([D, D, D, D, r]), 1.0)
    assert moving._streak[4] == 1


def test_a_vehicle_that_gets_under_way_believes_a_long_silence():
    """The age counts at rest too: held 5 periods at rest, a vehicle that moves off (faster than stopped_mps)
    believes the silence at once, since it has lasted longer than hold_periods."""
    hold = SonarHold(D, 1.0, 2)
    seq = [(8.0, 0.0)] * 3 + [(D, 0.0)] * 5 + [(D, 1.0)]
    assert [float(hold(np.array([D, D, r, D, D]), v)[2]) for r, v in seq] == [8.0] * 8 + [D]


@pytest.mark.parametrize("bad", [{"stopped_periods": 1}, {"stopped_periods": 2.5}, {"stopped_mps": -0.1},
                                 {"stopped_mps": float("nan")}, {"stopped_mps": True}, {"stopped_confirm": 0}])
def test_bad_settings_of_the_hold_at_rest_are_refused_by_name(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        SonarHold(D, 1.0, 2, **bad)


def test_the_held_range_never_goes_below_zero_and_reset_forgets():
    hold = SonarHold(D, period_s=1.0, hold_periods=3)
    hold(np.full((2, 5), 3.0), np.array([4.0, 1.0]))
    np.testing.assert_allclose(hold(np.full((2, 5), D), np.array([[4.0], [1.0]])), [[0.0] * 5, [2.0] * 5])
    hold.reset()
    np.testing.assert_array_equal(hold(np.full((2, 5), D), 1.0), D)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.5, 4.0), st.integers(0, 4))
def test_the_held_reading_is_never_farther_than_the_truth(seed, speed, periods):
    """Approaching a wall head-on through 30 % dropouts: every reading the hold emits is <= the true range."""
    rng = np.random.default_rng(seed)
    hold = SonarHold(D, period_s=1.0, hold_periods=periods)
    true = np.clip(45.0 - speed * np.arange(12), 0.0, None)[:, None].repeat(5, axis=1)
    for t in range(len(true)):
        raw = np.where(rng.random(5) < 0.3, D, true[t])
        out = hold(raw, speed)
        assert np.all((out <= true[t] + 1e-9) | (out == D))
        if periods == 0:
            np.testing.assert_array_equal(out, raw)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"range_m": -1.0, "period_s": 1.0}, "range_m"),
    ({"range_m": D, "period_s": 0.0}, "period_s"),
    ({"range_m": D, "period_s": 1.0, "hold_periods": -1}, "hold_periods"),
    ({"range_m": D, "period_s": 1.0, "hold_periods": 1.5}, "hold_periods"),
    ({"range_m": D, "period_s": 1.0, "confirm": 0}, "confirm"),
])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SonarHold(**kwargs)


def test_bad_shapes_are_refused():
    hold = SonarHold(D, 1.0)
    with pytest.raises(ValueError, match=r"shape \(5,\) or \(N, 5\)"):
        hold(np.zeros(4), 1.0)
    with pytest.raises(ValueError, match="one per vehicle"):
        hold(np.zeros((3, 5)), np.ones(2))


class Recorder:
    """Commands straight ahead at 2 m/s and remembers every sonar row it was given."""

    def __init__(self):
        self.seen = []

    def __call__(self, sonar, target_angle, speed):
        self.seen.append(np.array(sonar))
        return np.tile([0.0, 0.0, 2.0], (len(sonar), 1))


def test_in_closed_loop_the_controller_behind_the_hold_sees_no_short_dropout():
    """A wall 40 m ahead, every sonar dropping out 10 % of the time: behind a 2-period hold the forward beam,
    once it has an echo, reads D only after three lost periods in a row (rare); the raw readings have many."""
    wall = Scenario(name="wall", env=Environment(obstacles=(Box((40.0, 200.0, 150.0), (45.0, 300.0, 250.0)),)),
                    max_time_s=17.0, disturbance=Disturbance(dropout_prob=0.1))
    inner = Recorder()
    held = HeldController(inner, SonarHold(D, 1.0, 2))
    batch = run_episodes([wall] * 64, held, seed=3)
    raw, seen = batch.sonar[:, :, 2], np.array(inner.seen)[:, :, 2]
    echoed = np.maximum.accumulate(raw < D, axis=0)
    assert (raw[echoed] >= D).sum() > 30  # the fault is really there
    lost = (seen >= D) & echoed
    assert lost.sum() <= 2
    assert np.all(seen[echoed] <= np.where(raw[echoed] < D, raw[echoed], np.inf))


READING = st.one_of(st.floats(0.0, 60.0), st.just(D), st.just(np.inf), st.just(np.nan), st.just(-np.inf))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.lists(READING, min_size=5, max_size=5), st.one_of(st.floats(0.0, 4.0), st.just(np.nan))),
                min_size=1, max_size=12), st.integers(0, 3), st.integers(1, 2))
def test_the_one_vehicle_path_equals_the_batch_path(seq, periods, confirm):
    one, batch = SonarHold(D, 1.0, periods, confirm), SonarHold(D, 1.0, periods, confirm)
    for sonar, speed in seq:
        a = one(np.array(sonar), speed)
        b = batch(np.array([sonar, sonar]), np.array([speed, speed]))
        np.testing.assert_array_equal(a, b[0])
        np.testing.assert_array_equal(a, b[1])


def test_a_speed_that_is_not_a_number_closes_the_held_echo_to_zero():
    hold = SonarHold(D, 1.0, 2)
    hold(np.array([20.0, D, D, D, D]), 2.0)
    assert hold(np.array([D, D, D, D, D]), np.nan)[0] == 0.0
