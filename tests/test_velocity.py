"""Contract 4: the velocity over ground (a Doppler velocity log) and the drift correction it feeds.

The numpy stage ``runtime.DriftCorrection`` is the reference: the file must give its commands on any sequence,
the simulator's log must read what a hand computation gives, and in a cross current the correction must keep
the course on the line where the nose-pointing controller drifts off it."""

import math

import numpy as np
import onnx
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fnn_torch import contract
from fnn_torch.contract import CONTRACT_V2, CONTRACT_V3, CONTRACT_V4, CONTRACT_V5
from fnn_torch.export.onnx import export_controller
from fnn_torch.models.auv import AUVController
from fnn_torch.rules import parse_rule_bases
from fnn_torch.runtime import DriftCorrection, HeldController, OnnxController, TrapEscape, flown
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import Disturbance, Scenario, dead_end, trap_set
from fnn_torch.sim.world import Environment
from tests.test_stateful import RULES, assert_same_flights, moved, readings


@pytest.fixture(scope="module")
def expert(tmp_path_factory):
    """The contract-4 file of the expert rules: pursuit exact in open water."""
    model = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")))
    return export_controller(model, tmp_path_factory.mktemp("expert") / "expert.onnx")["path"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """(contract-2, -3, -4 and -5 files) of the same networks."""
    folder, model = tmp_path_factory.mktemp("velocity"), moved()
    return tuple(export_controller(model, folder / f"c{k}.onnx", contract=c)["path"]
                 for k, c in ((2, CONTRACT_V2), (3, CONTRACT_V3), (4, CONTRACT_V4), (5, CONTRACT_V5)))


def test_the_drift_angles_are_the_course_over_grounds_off_the_nose_by_hand():
    v = np.array([[4.0, 0.4, 0.0],  # a 0.4 m/s current from the right at 4 m/s: atan(0.1) to the left
                  [2.0, 0.0, -0.2],  # sinking at 0.2 m/s: atan(0.1) down
                  [4.0, -8.0, 0.0],  # beyond the limit: 30 deg
                  [0.3, 0.4, 0.0],  # slower over ground than the floor: no course, no correction
                  [np.nan, 0.1, 0.0], [4.0, np.nan, 0.0], [4.0, 0.0, np.inf], [np.inf, 0.4, 0.0]])
    a = math.degrees(math.atan(0.1))
    want = [[a, 0.0], [0.0, -a], [-30.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    assert contract.drift_angles(v) == pytest.approx(np.array(want), abs=1e-12)
    as_torch = contract.drift_angles(torch.tensor(v, dtype=torch.float64)).numpy()
    assert as_torch == pytest.approx(np.array(want), abs=1e-12)
    # the target angles less the drift: the goal dead ahead of a vehicle drifting left now lies to its right
    assert contract.correct_target(np.zeros((1, 2)), v[:1]) == pytest.approx(np.array([[-a, 0.0]]))


def test_the_file_states_its_velocity_input_and_its_correction(files):
    proto = onnx.load(files[2])
    assert [i.name for i in proto.graph.input] == ["sonar", "target_angle", "speed", "altitude", "state", "velocity"]
    m = OnnxController.load(files[2]).metadata
    assert m.contract == CONTRACT_V4
    assert (m.drift_min_mps, m.drift_max_deg) == (contract.DRIFT_MIN_MPS, contract.DRIFT_MAX_DEG)


def velocities(rng, n: int, steps: int, loss: float):
    """A random walk of velocities over ground: forward 0-4.5 m/s, across up to +-1.5 m/s, with losses of lock."""
    v = np.column_stack([rng.uniform(0.0, 4.0, n), rng.uniform(-0.5, 0.5, (n, 2))])
    for _ in range(steps):
        v = np.clip(v + rng.normal(0.0, 0.1, (n, 3)), [-0.5, -1.5, -1.5], [4.5, 1.5, 1.5])
        out = v.copy()
        out[rng.random(n) < loss] = np.nan
        yield out.astype(np.float32)


@pytest.mark.parametrize("batch, contract_file", [(1, 2), (64, 2), (64, 3)])  # files[2]: contract 4, [3]: 5
@settings(max_examples=1, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), dropout=st.floats(0.0, 0.4), nan=st.floats(0.0, 0.05),
       loss=st.floats(0.0, 0.3), reset_every=st.integers(500, 2000))
def test_the_file_gives_the_numpy_stacks_commands_with_any_velocity(files, batch, contract_file, seed, dropout, nan,
                                                                     loss, reset_every):
    """5,000 periods of readings (dropouts, NaN, +-inf) and velocities over ground (losses of bottom lock among
    them): the contract-4 or -5 file through onnxruntime commands what ``DriftCorrection(TrapEscape.wrap(
    HeldController.wrap(file/2)))`` commands, to 1e-4, and the correction moved the commands (a contract-4 file's
    escape without the memory of a lost side echo, contract 5's with it)."""
    memory = contract_file == 3
    stack = DriftCorrection(TrapEscape.wrap(HeldController.wrap(OnnxController.load(files[0])), memory=memory))
    whole, blind = OnnxController.load(files[contract_file]), OnnxController.load(files[1])
    rng, worst, moved_by = np.random.default_rng(seed), 0.0, 0.0
    walk = zip(readings(rng, batch, 5_000, dropout, nan, 0.4), velocities(rng, batch, 5_000, loss), strict=True)
    for t, ((sonar, target, speed, altitude), velocity) in enumerate(walk):
        if t and t % reset_every == 0:
            for c in (stack, whole, blind):
                c.reset()
        args = (sonar, target, speed, altitude) if batch > 1 else (sonar[0], target[0], speed[0], altitude[0])
        v = velocity if batch > 1 else velocity[0]
        got = whole.step(*args, velocity=v)
        worst = max(worst, float(np.abs(np.asarray(stack(*args, velocity=v)) - got).max()))
        moved_by = max(moved_by, float(np.abs(got - blind.step(*args)).max()))
    assert worst <= 1e-4
    assert moved_by > 1.0  # the velocity did change commands


def test_a_file_fed_no_velocity_or_nan_commands_as_contract_3(files):
    c3, c4 = OnnxController.load(files[1]), OnnxController.load(files[2])
    sonar, target = np.array([30.0, 50, 20, 50, 50], np.float32), np.array([12.0, -3.0], np.float32)
    speed, altitude = np.array([2.0], np.float32), np.array([30.0], np.float32)
    want = c3.step(sonar, target, speed, altitude)
    assert c4.step(sonar, target, speed, altitude) == pytest.approx(want, abs=1e-5)
    c4.reset()
    assert c4.step(sonar, target, speed, altitude, velocity=np.full(3, np.nan, np.float32)) == pytest.approx(
        want, abs=1e-5)
    # the single-vehicle path and the batch path read a velocity alike
    v = np.array([3.0, 0.6, 0.0], np.float32)
    c4.reset()
    one = c4.step(sonar, target, speed, altitude, velocity=v)
    c4.reset()
    batch = c4.step(sonar[None], target[None], speed[None], altitude[None], velocity=v[None])
    assert one == pytest.approx(batch[0], abs=1e-6) and abs(one[0] - want[0]) > 0.1


def test_velocity_given_to_a_file_without_the_input_or_in_the_wrong_shape_is_refused(files):
    c3, c4 = OnnxController.load(files[1]), OnnxController.load(files[2])
    one = (np.full(5, 50.0, np.float32), np.zeros(2, np.float32), np.array([2.0], np.float32),
           np.array([30.0], np.float32))
    with pytest.raises(ValueError, match="no velocity input"):
        c3.step(*one, velocity=np.zeros(3, np.float32))
    with pytest.raises(ValueError, match=r"velocity must have shape \(3,\)"):
        c4.step(*one, velocity=np.zeros(2, np.float32))
    with pytest.raises(ValueError, match=r"velocity must have shape \(2, 3\)"):
        c4.step(*(np.stack([a, a]) for a in one), velocity=np.zeros((2, 2), np.float32))
    blind = c4.with_stages(True, False)  # flown without the input: a wrong shape is still refused
    with pytest.raises(ValueError, match=r"velocity must have shape \(3,\)"):
        blind.step(*one, velocity=np.zeros(7, np.float32))


def test_flown_puts_the_numpy_correction_in_front_of_a_file_that_lacks_it(files):
    c2, c3, c4, c5 = (OnnxController.load(f) for f in files)
    assert flown(c5, velocity=True) is c5 and c5.reads_velocity
    assert isinstance(flown(c2, velocity=True), DriftCorrection) and isinstance(flown(c3, velocity=True),
                                                                                 DriftCorrection)
    assert flown(c4, velocity=True) is c4 and c4.reads_velocity
    assert flown(c3) is c3  # by default without the log, as python train.py trains and flies
    blind = flown(c4)
    assert not blind.reads_velocity and blind.session is c4.session


class Logged:
    """Records the velocity the simulator gives; flies straight on at 2 m/s."""

    reads_velocity = True

    def __init__(self):
        self.seen = []

    def __call__(self, sonar, target_angle, speed, velocity=None):
        self.seen.append(velocity.copy())
        return np.tile([0.0, 0.0, 2.0], (len(sonar), 1))


@pytest.mark.parametrize("heading_deg, current, want", [(0.0, (0.0, 0.3, 0.0), (2.0, 0.3, 0.0)),
                                                        (90.0, (0.0, 0.3, 0.0), (2.3, 0.0, 0.0)),
                                                        (0.0, (-0.5, 0.0, 0.1), (1.5, 0.0, 0.1))])
def test_the_simulators_log_reads_the_velocity_over_ground_in_the_body_frame(heading_deg, current, want):
    """At 2 m/s in a current: a cross current from the right reads to the left, one from astern adds to the
    speed, a head current takes from it and an upwelling reads up; NaN before the first fix."""
    s = Scenario(name="open", env=Environment(), start=(0.0, 250.0, 200.0), goal=(400.0, 250.0, 200.0),
                 speed_mps=2.0, heading_deg=heading_deg, plane="free", max_time_s=10.0,
                 disturbance=Disturbance(current_mps=current))
    log = Logged()
    run_episodes([s], log, path_ratio=False)
    assert np.isnan(log.seen[0]).all()
    assert log.seen[5][0] == pytest.approx(want, abs=1e-9)


class Turning(Logged):
    """Turns left at 8 deg a period at 2 m/s."""

    def __call__(self, sonar, target_angle, speed, velocity=None):
        self.seen.append(velocity.copy())
        return np.tile([8.0, 0.0, 2.0], (len(sonar), 1))


@pytest.mark.parametrize("plant", ["kinematic", "lag 1 s", "remus100"])
def test_a_turning_vehicle_in_still_water_reads_no_drift(plant):
    """In still water the course over ground is the nose's, turning or not, on every plant (a log that read the
    chord of the last period would read part of the turn as drift on a lagged plant or the REMUS, and feed the
    turn with it); on the REMUS only its sideslip in the turn, which a log does measure (2.2 deg at 8 deg a
    period and 2 m/s)."""
    from fnn_torch.faults import mismatched_plant
    from fnn_torch.sim.vehicle import VehicleParams

    s = Scenario(name="open", env=Environment(), speed_mps=2.0, plane="horizontal", max_time_s=30.0)
    log = Turning()
    run_episodes([s], log, path_ratio=False, plant=None if plant == "kinematic" else mismatched_plant(
        plant, VehicleParams()))
    drift = contract.drift_angles(np.stack(log.seen[10:])[:, 0])[:, 0]
    assert np.abs(drift).max() < (3.0 if plant == "remus100" else 1e-9)


def test_the_logs_faults_are_drawn_apart_from_the_sonars():
    """Noise and losses of lock as stated, and a controller that reads the log meets the same sonar faults as
    one that does not."""
    s = dead_end(36.0, 200.0, -8.0).with_disturbance(Disturbance(noise_std_m=1.0, dropout_prob=0.1,
                                                                 current_mps=(0.0, 0.3, 0.0), velocity_noise_mps=0.05,
                                                                 bottom_lock_loss_prob=0.2), suffix="+faults")
    log = Logged()
    with_log = run_episodes([s] * 50, log, seed=3, path_ratio=False, max_time_s=30.0)

    class Blind(Logged):
        reads_velocity = False

        def __call__(self, sonar, target_angle, speed):
            return np.tile([0.0, 0.0, 2.0], (len(sonar), 1))

    without = run_episodes([s] * 50, Blind(), seed=3, path_ratio=False, max_time_s=30.0)
    assert np.array_equal(with_log.sonar, without.sonar)
    seen = np.stack(log.seen[5:])  # (T, 50, 3), at 2 m/s heading 0 in 0.3 m/s from the right: (2, 0.3, 0)
    lost = np.isnan(seen[..., 0])
    assert lost.mean() == pytest.approx(0.2, abs=0.03)
    assert np.isnan(seen[lost]).all()
    error = seen[~lost] - [2.0, 0.3, 0.0]
    assert error.mean(axis=0) == pytest.approx([0.0, 0.0, 0.0], abs=0.01)
    assert error.std(axis=0) == pytest.approx([0.05] * 3, rel=0.1)


def test_in_a_cross_current_the_correction_keeps_the_course_on_the_line(expert):
    """Open water, 0.4 m/s across the track: the nose pointed at the goal drifts off the line (eq. 2-6 steer
    the nose, not the course) and ends metres to the left; the course pointed at it stays within a metre."""
    s = Scenario(name="open+current", env=Environment(), disturbance=Disturbance(current_mps=(0.0, 0.4, 0.0)),
                 plane="horizontal")
    whole = OnnxController.load(expert)
    blind = run_episodes([s], flown(whole, velocity=False))
    corrected = run_episodes([s], flown(whole, velocity=True))
    assert blind.metrics["reached"][0] and corrected.metrics["reached"][0]
    assert blind.metrics["max_cross_track_m"][0] > 3.0
    assert corrected.metrics["max_cross_track_m"][0] < 1.0


def test_the_dead_end_that_a_cross_current_carries_the_vehicle_into_is_passed_with_the_log(expert):
    """The dead end 36 m wide beside the track, 0.4 m/s across it (``trap_set``): drifting, the vehicle meets the
    end of its wall, which no beam saw, and collides; with the log its course stays on the line, inside the
    dead end, and it follows a wall out."""
    s = next(x for x in trap_set() if x.name == "dead_end_36x200-8+current+0.4")
    whole = OnnxController.load(expert)
    blind = run_episodes([s], flown(whole, velocity=False), path_ratio=False).metrics
    corrected = run_episodes([s], flown(whole, velocity=True), path_ratio=False).metrics
    assert blind["collided"][0]
    assert not corrected["collided"][0]


@pytest.mark.parametrize("contract_file", [2, 3])  # files[2]: contract 4, files[3]: contract 5
def test_the_file_flies_the_same_flights_as_the_numpy_stack_with_the_log(files, contract_file):
    """The trap set (currents, sonar and log faults): the contract-4 or -5 file alone and the contract-2 file behind
    the numpy stages (the escape's memory of a lost side echo as the file has it), both given the log, fly the same
    flights."""
    flights = trap_set()
    memory = contract_file == 3
    stack = DriftCorrection(TrapEscape.wrap(HeldController.wrap(OnnxController.load(files[0])), memory=memory))
    a = run_episodes(flights, stack, path_ratio=False).metrics
    b = run_episodes(flights, OnnxController.load(files[contract_file]), path_ratio=False).metrics
    assert_same_flights(a, b)
