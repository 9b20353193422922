"""The REMUS 100 model (fnn_torch.sim.remus): laws of the equations, behaviour against Prestero's numbers,
the limits measured from it, bad input, and contract-1 controllers flying on it."""

from pathlib import Path

import numpy as np
import pytest

from fnn_torch.hull import Remus100
from fnn_torch.sim import remus
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.plant import Kinematic, Lagged, make_plant
from fnn_torch.sim.scenarios import make_scenarios
from fnn_torch.sim.vehicle import VehicleParams, VehicleState
from fnn_torch.spec import DYNAMICS

HULL = Remus100()


@pytest.fixture(scope="module")
def remus_vehicle():
    return remus.measured_limits(HULL, VehicleParams(length_m=1.33))


def _accelerations(hull, u=1.5, rudder=0.0, stern=0.0, rpm=None, nu=None):
    nu = np.array([[u, 0, 0, 0, 0, 0]], float) if nu is None else nu
    rpm = np.array([u * remus.rpm_per_mps(hull) if rpm is None else rpm], float)
    forces = remus.body_rates(hull, np.zeros((1, 3)), nu, np.array([rudder]), np.array([stern]), rpm)
    return (forces @ np.linalg.inv(remus.mass_matrix(hull)).T)[0]


def test_straight_and_level_is_an_equilibrium_at_neutral_buoyancy():
    """Thrust at the steady shaft speed balances the axial drag and nothing else acts (no propeller torque)."""
    hull = Remus100(torque_ref_nm=0.0)
    for u in (0.5, 1.5, 2.4):
        np.testing.assert_allclose(_accelerations(hull, u), 0.0, atol=1e-12)
    assert np.abs(_accelerations(Remus100(torque_ref_nm=0.0, net_buoyancy_n=7.0))[2]) > 0.05  # light: it rises


def test_without_thrust_it_slows_down_and_never_reverses():
    plant = remus.Remus100Plant(HULL, VehicleParams(max_speed_mps=3.0))
    state = VehicleState.create(np.zeros((1, 3)), speed=2.0)
    plant.reset(state)
    speeds = []
    for _ in range(60):
        plant.open_loop(0.0, 0.0, 0.0, seconds=1.0)
        speeds.append(plant.nu[0, 0])
    assert np.all(np.diff(speeds) < 0) and speeds[-1] > 0
    # axial drag alone: du/dt = X_uu u^2 / (m - X_udot), so 1/u grows by -X_uu / (m - X_udot) per second
    assert 1 / speeds[-1] - 1 / 2.0 == pytest.approx(-HULL.x_uu / (HULL.mass_kg - HULL.x_udot) * 60, rel=0.1)


def test_steady_speed_at_1500_rpm_is_prestero_s():
    """Prestero: 3.86 N of thrust at 1500 rpm against X_uu = -1.62 kg/m, his nominal 1.5 m/s."""
    speed = remus.steady_speed(HULL, [1500.0])[0]
    assert speed == pytest.approx(np.sqrt(3.86 / 1.62), rel=2e-3)
    assert speed == pytest.approx(1.5, rel=0.05)


def test_a_stern_plane_step_pitches_the_nose_down_at_the_fin_moment_over_the_pitch_inertia():
    """Right after a step the only new force is the fin's: q_dot = M_uuds u^2 delta / (I_yy - M_qdot), to
    within the small coupling of the mass matrix (z_g, Z_qdot)."""
    delta, u = np.deg2rad(10.0), 1.5
    q_dot = _accelerations(Remus100(torque_ref_nm=0.0), u, stern=delta)[4]
    expected = HULL.m_uuds * u * u * delta / (HULL.i_yy - HULL.m_qdot)
    assert q_dot < 0
    assert q_dot == pytest.approx(expected, rel=0.05)


def test_prestero_s_hull_is_directionally_unstable_and_the_autopilot_holds_it():
    """C = Y_uv N_ur - N_uv (Y_ur - m) < 0: with the fins fixed at 0 the hull falls into a turn; under the
    heading autopilot it flies straight."""
    assert HULL.y_uv * HULL.n_ur - HULL.n_uv * (HULL.y_ur - HULL.mass_kg) < 0
    plant = remus.Remus100Plant(HULL, VehicleParams(max_speed_mps=3.0))
    plant.reset(VehicleState.create(np.zeros((1, 3)), speed=1.5))
    plant.open_loop(0.0, 0.0, 1500.0, seconds=60.0)
    assert abs(np.rad2deg(plant.nu[0, 5])) > 5  # deg/s
    held = remus.fly(HULL, [1.5], np.array([[0.0, 0.0, 1.5]]), 60)[-1]
    assert abs(held.heading[0]) < np.deg2rad(1) and abs(held.pos[0, 1]) < 1.0 and abs(held.pos[0, 2]) < 1.0


def test_the_turning_radius_hardly_depends_on_speed_and_feeds_s_c(remus_vehicle):
    """Fin and hull forces all grow with u^2, so the tightest turn's radius is nearly the same at every speed;
    the metadata's heading rate is the one that gives S_c = R(V_max) + l at the top speed."""
    table = remus.turn_table(HULL, [0.5, 1.0, 1.5])
    assert np.ptp(table["radius_m"]) < 0.15 * table["radius_m"].mean()
    assert 3 < table["radius_m"].mean() < 15  # a 1.33 m torpedo: a few hull lengths
    top = remus.turn_table(HULL, [remus_vehicle.max_speed_mps])
    r_from_rate = top["speed_mps"][0] / np.deg2rad(remus_vehicle.max_heading_rate_dps)
    assert r_from_rate == pytest.approx(top["radius_m"][0], rel=0.05)


def test_measured_limits_bound_the_model(remus_vehicle):
    v = remus_vehicle
    assert v.dynamics == "remus100" and v.hull == HULL
    assert v.max_speed_mps == pytest.approx(np.sqrt(3.86 / 1.62) * HULL.rpm_max / 1500, rel=0.01)
    speeds = np.array([0.75, 1.5, v.max_speed_mps])
    assert np.all(remus.stopping_distance(HULL, speeds) <= speeds ** 2 / (2 * v.max_accel_mps2) + 1e-9)


def test_the_sub_step_converges():
    """The autopilots sample at the sub-step too, so a finer one changes them as well: over 30 s and 50 m of
    turning and climbing the paths of 0.05 s and 0.01 s agree to 25 cm (0.5 % of the distance flown)."""
    command = np.array([[8.0, 3.0, 2.0]])
    fine = remus.fly(Remus100(substep_s=0.01), [1.0], command, 30)[-1]
    coarse = remus.fly(HULL, [1.0], command, 30)[-1]
    np.testing.assert_allclose(coarse.pos, fine.pos, atol=0.25)


def test_a_broken_command_holds_the_course_and_stops():
    states = remus.fly(HULL, [1.5], np.array([[np.nan, np.inf, np.nan]]), 40)
    assert abs(states[-1].heading[0]) < np.deg2rad(1) and abs(states[-1].pitch[0]) < np.deg2rad(1)
    assert states[-1].speed[0] < 0.05


@pytest.mark.parametrize(("field", "value"), [("mass_kg", -1.0), ("i_yy", 0.0), ("fin_max_deg", 0.0),
                                              ("x_uu", 1.0), ("rpm_max", float("nan"))])
def test_impossible_hull_numbers_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"Remus100.{field}"):
        Remus100(**{field: value})


def test_a_sub_step_longer_than_the_control_period_is_refused():
    with pytest.raises(ValueError, match="substep_s"):
        VehicleParams(dynamics="remus100", hull=Remus100(substep_s=2.0))
    with pytest.raises(ValueError, match="dynamics must be one of"):
        VehicleParams(dynamics="submarine")


def test_the_plant_follows_the_vehicle_s_dynamics(remus_vehicle):
    assert DYNAMICS == ("kinematic", "remus100")
    assert isinstance(make_plant(VehicleParams()), Kinematic)
    assert isinstance(make_plant(remus_vehicle), remus.Remus100Plant)


def test_a_lag_delays_the_turn_and_then_follows_it():
    """First-order lag tau on the turn rate: after one 1 s period of 10 deg/s, 10 (1 - tau (1 - e^(-1/tau)))
    degrees; in the long run 10 deg per period."""
    params = VehicleParams()
    state = VehicleState.create(np.zeros((1, 3)), speed=2.0)
    plant = Lagged(params, lag_s=1.0, substep_s=0.001)
    plant.reset(state)
    first = plant.step(state, np.array([[10.0, 0.0, 2.0]]), plane="horizontal")
    assert np.rad2deg(first.heading[0]) == pytest.approx(10 * (1 - (1 - np.exp(-1.0))), rel=0.01)
    for _ in range(10):
        last, first = first, plant.step(first, np.array([[10.0, 0.0, 2.0]]), plane="horizontal")
    assert np.rad2deg(first.heading[0] - last.heading[0]) == pytest.approx(10.0, abs=0.01)


def test_the_teacher_reaches_the_paper_goals_on_a_remus(remus_vehicle):
    from fnn_torch.sim.controllers import Teacher
    from fnn_torch.sim.sonar import SonarConfig

    scenarios = make_scenarios("paper_horizontal") + make_scenarios("paper_vertical")
    batch = run_episodes(scenarios, Teacher(remus_vehicle, SonarConfig()), remus_vehicle, path_ratio=False)
    assert batch.metrics["reached"].all() and not batch.metrics["collided"].any()
    assert batch.metrics["time_s"].min() > 500 / remus_vehicle.max_speed_mps  # no faster than its top speed


@pytest.mark.parametrize("contract", ["fnn_torch.controller/1", "shipped"])
def test_a_controller_file_made_for_the_kinematic_vehicle_flies_a_remus(contract, default_run, tmp_path):
    """Unchanged, a contract-1 file of the expert rules and the shipped (contract-2) controller avoid the
    paper's obstacles on the REMUS, flown with the limits their metadata state."""
    import yaml

    from fnn_torch.evaluate import metadata_vehicle
    from fnn_torch.export.onnx import export_controller
    from fnn_torch.models.auv import AUVController
    from fnn_torch.rules import parse_rule_bases
    from fnn_torch.runtime import HeldController, OnnxController

    if contract == "shipped":
        path = default_run / "controller.onnx"
    else:
        rules = yaml.safe_load((Path(__file__).parents[1] / "configs/rule_base/expert.yaml").read_text())
        model = AUVController(parse_rule_bases(rules, ("heading", "pitch", "speed")), VehicleParams())
        path = export_controller(model, tmp_path / "v1.onnx", contract=contract)["path"]
    ctrl = OnnxController.load(path)
    vehicle = metadata_vehicle(ctrl.metadata, "remus100")
    scenarios = make_scenarios("paper_horizontal") + make_scenarios("paper_vertical")
    batch = run_episodes(scenarios, HeldController.wrap(ctrl, 2), vehicle, path_ratio=False)
    assert batch.metrics["reached"].all() and not batch.metrics["collided"].any()


def test_a_remus_flight_records_its_fins_and_shaft_within_their_limits(remus_vehicle):
    from fnn_torch.sim.controllers import PotentialField

    batch = run_episodes(make_scenarios("paper_free"), PotentialField(remus_vehicle), remus_vehicle, path_ratio=False)
    a = batch.actuators[: batch.n_steps[0] + 1, 0]
    assert np.abs(a[:, :2]).max() <= HULL.fin_max_deg + 1e-9 and np.abs(a[:, :2]).max() > 1.0
    assert np.abs(a[:, 2]).max() <= HULL.rpm_max + 1e-9
    assert run_episodes(make_scenarios("paper_free"), PotentialField(), path_ratio=False).actuators is None


def test_the_fault_sweep_flies_each_mismatched_plant_once():
    from fnn_torch.faults import PLANTS, fault_sweep, mismatched_plant
    from fnn_torch.sim.controllers import Teacher

    scenarios = make_scenarios("paper_horizontal")
    rows = fault_sweep({"teacher": Teacher()}, scenarios, levels={"noise_std_m": (0.0,)}, plants=PLANTS)
    plant_rows = [r for r in rows if r["fault"] == "plant"]
    assert [r["level"] for r in plant_rows] == list(PLANTS) and all(r["episodes"] == 1 for r in plant_rows)
    assert isinstance(mismatched_plant("lag 0.5 s", VehicleParams()), Lagged)
    assert mismatched_plant("accel x0.5", VehicleParams()).params.max_accel_mps2 == 0.25
    with pytest.raises(ValueError, match="unknown plant mismatch 'lag'"):
        fault_sweep({"teacher": Teacher()}, scenarios, plants=("lag",))


@pytest.mark.parametrize(("override", "names"), [
    ("vehicle.max_speed_mps=3", "vehicle.max_speed_mps is measured from the remus100 model"),
    ("vehicle.hull.mass_kg=-1", "Remus100.mass_kg must be a finite number > 0"),
    ("vehicle.hull.substep_s=2", "Remus100.substep_s"),
])
def test_a_remus_config_with_impossible_numbers_is_refused_before_any_flight(override, names):
    from hydra import compose, initialize_config_dir

    from fnn_torch.config import build_job, register

    register()
    root = Path(__file__).parents[1] / "configs"
    with initialize_config_dir(config_dir=str(root), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["vehicle=remus100", override])
    with pytest.raises(ValueError, match=names):
        build_job(cfg)


def test_the_hull_is_refused_on_the_kinematic_vehicle():
    from fnn_torch.config import vehicle_params

    with pytest.raises(ValueError, match=r"vehicle\.hull\.fin_max_deg: the hull applies to vehicle=remus100 only"):
        vehicle_params({"hull": {"fin_max_deg": 20.0}})


def test_the_tightest_turn_is_steady_not_a_wrapped_heading_error():
    """The turn's demand stays a fixed lead ahead (under a quarter turn), so the rate settles: every period of
    the last 20 turns the same amount, within 2 %."""
    states = remus.fly(HULL, [2.0], np.array([[45.0, 0.0, 2.0]]), 60, plane="horizontal",
                       vehicle=VehicleParams(max_speed_mps=10.0, max_heading_rate_dps=45.0))
    per_period = np.diff(np.unwrap([s.heading[0] for s in states]))[-20:]
    assert np.ptp(per_period) < 0.02 * np.abs(per_period).mean()


def test_a_hull_that_cannot_reverse_cannot_fly_the_stop_envelope():
    coasting = Remus100(reverse=False)
    assert np.isinf(remus.stopping_distance(coasting, [1.0])[0])
    with pytest.raises(ValueError, match=r"vehicle\.hull\.reverse=false.*stop_envelope=false"):
        remus.measured_limits(coasting, VehicleParams())
    v = remus.measured_limits(coasting, VehicleParams(stop_envelope=False))
    assert v.max_accel_mps2 == pytest.approx(-HULL.x_uu * v.max_speed_mps ** 2 / (HULL.mass_kg - HULL.x_udot))


def test_a_small_pitch_limit_still_measures_a_pitch_rate():
    assert 0 < remus.pitch_rate(Remus100(max_pitch_deg=10.0), 2.0) <= 10.0


def test_train_py_on_the_remus_ships_a_file_that_states_the_model_s_limits(tmp_path, train_here):
    """``python train.py vehicle=remus100 experiment=smoke``: the exported controller's metadata are the
    limits measured from the model (not the kinematic vehicle's), and it flies the REMUS. (The closed-loop
    stage and the evaluation, which decide nothing here, are left out.)"""
    from fnn_torch.evaluate import metadata_vehicle
    from fnn_torch.runtime import HeldController, OnnxController

    out = tmp_path / "run"
    train_here("vehicle=remus100", "experiment=smoke", f"data.root={tmp_path / 'data'}", "plots=false",
               "closed_loop=none", "evaluate=false", out=out)
    measured = remus.measured_limits(HULL, VehicleParams(length_m=1.33))
    m = OnnxController.load(out / "controller.onnx").metadata
    assert m.max_speed_mps == pytest.approx(measured.max_speed_mps, abs=1e-6)
    assert m.max_heading_change_deg == pytest.approx(measured.max_heading_change_deg, abs=1e-6)
    assert m.max_pitch_change_deg == pytest.approx(measured.max_pitch_change_deg, abs=1e-6)
    assert m.max_accel_mps2 == pytest.approx(measured.max_accel_mps2, abs=1e-6)
    assert m.vehicle_length_m == pytest.approx(1.33)
    ctrl = OnnxController.load(out / "expert.onnx")  # the expert rules, their speed levels scaled to 2.47 m/s
    batch = run_episodes(make_scenarios("paper_horizontal"), HeldController.wrap(ctrl, 2),
                         metadata_vehicle(ctrl.metadata, "remus100"), path_ratio=False)
    assert batch.metrics["reached"][0] and not batch.metrics["collided"][0]
    assert batch.speed.max() <= measured.max_speed_mps + 0.05


def test_the_measured_limits_are_not_changed_by_a_vehicle_built_from_them():
    """The measurement is cached per hull: a coasting hull's limits without the envelope do not make a later
    build with the envelope look as if the hull could stop."""
    coasting = Remus100(reverse=False, rpm_max=2300.0)  # a hull of its own, not measured by another test
    remus.measured_limits(coasting, VehicleParams(stop_envelope=False))
    with pytest.raises(ValueError, match=r"vehicle\.hull\.reverse=false"):
        remus.measured_limits(coasting, VehicleParams())
