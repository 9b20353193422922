"""The paper's three networks: preprocessing by hand, the expert rules at their centres, fail-safes, mirror law."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fnn_torch.models.auv import NETWORKS, AUVController, AUVNetConfig, TorchController
from fnn_torch.rules import RuleError, parse_rule_bases
from fnn_torch.sim.vehicle import VehicleParams

EXPERT = Path(__file__).resolve().parents[1] / "configs" / "rule_base" / "expert.yaml"
EXPERT_MODEL = AUVController(parse_rule_bases(yaml.safe_load(EXPERT.read_text()), ("heading", "pitch", "speed")))
D = 50.0  # default sonar range, m
S_C_TOP = 4.0 / math.radians(10.0) + 3.0  # S_c at 4 m/s: V / omega_max + l = 25.918 m
ANGLE_CENTRES = (-90.0, -30.0, -10.0, 0.0, 10.0, 30.0, 90.0)  # NB .. PB (configs/net/default.yaml)


@pytest.fixture(scope="module")
def spec() -> dict:
    return yaml.safe_load(EXPERT.read_text())


@pytest.fixture(scope="module")
def model(spec) -> AUVController:
    """The expert rules' own commands: without the stop envelope, whose cap on V test_contract.py and
    test_export_runtime.py hold."""
    return AUVController(parse_rule_bases(spec, tuple(NETWORKS)), VehicleParams(stop_envelope=False)).eval()


def t32(a) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float32))


@torch.no_grad()
def command(model, sonar, target_angle=(0.0, 0.0), speed=2.0) -> np.ndarray:
    """One command [H, P, V] (or (N, 3) for batched inputs)."""
    sonar, target_angle = np.atleast_2d(sonar), np.atleast_2d(target_angle)
    speed = np.full((len(sonar), 1), speed) if np.ndim(speed) == 0 else np.asarray(speed).reshape(-1, 1)
    out = model(t32(sonar), t32(target_angle), t32(speed)).numpy()
    return out[0] if len(out) == 1 else out


# --- preprocessing by hand -----------------------------------------------------------------------------------


def test_s_c_at_top_speed_is_25_918_m(model):
    """By hand: R = V / omega_max = 4 m/s / 0.17453 rad/s = 22.918 m, plus l = 3 m (eq. 7)."""
    assert model.limit_distance(t32([[4.0]])).item() == pytest.approx(25.918, abs=1e-3)


@pytest.mark.parametrize(("speed", "s_c"), [
    (4.0, S_C_TOP), (0.0, 3.0), (2.0, 2.0 / math.radians(10.0) + 3.0),
    (9.0, S_C_TOP), (-1.0, 3.0),  # clamped to the vehicle's speed range
    (math.nan, S_C_TOP), (math.inf, S_C_TOP), (-math.inf, S_C_TOP),  # non-finite: the top speed (fail safe)
])
def test_limit_distance(model, speed, s_c):
    assert model.limit_distance(t32([[speed]])).item() == pytest.approx(s_c, rel=1e-5)


@pytest.mark.parametrize(("speed", "d", "u"), [
    (4.0, 0.0, 0.0),
    (4.0, S_C_TOP / 2, 0.5),  # d < S_c: d / S_c
    (4.0, 0.9 * S_C_TOP, 0.9),
    (4.0, S_C_TOP, 1.0),  # d >= S_c: 1 + (d - S_c) / (D - S_c)
    (4.0, (S_C_TOP + D) / 2, 1.5),
    (4.0, D, 2.0),
    (4.0, 80.0, 2.0),  # beyond the range: D
    (0.0, 1.5, 0.5),  # S_c(0) = l = 3 m
    (0.0, 3.0 + 47.0 / 4, 1.25),
    (4.0, math.nan, 0.0),  # invalid reading: an obstacle at 0 m
    (4.0, math.inf, 2.0),  # no return: D
    (4.0, -math.inf, 0.0),  # too close: 0 m
    (4.0, -5.0, 0.0),
])
def test_distance_features_by_hand(model, speed, d, u):
    got = model.distance_features(t32([[d] * 5]), t32([[speed]]))
    assert got.shape == (1, 5)
    assert got.numpy() == pytest.approx(np.full((1, 5), u), abs=1e-5)


def test_initial_distance_mfs_cross_where_the_docs_say(model):
    """I/O cross at u = (0.3 * 0.35 + 1.3 * 0.5) / 0.85 = 0.888 (d = 0.89 S_c), O/D at
    (1.3 * 0.12 + 2.0 * 0.35) / 0.47 = 1.821 (d = S_c + 0.82 (D - S_c)); there the two memberships agree."""
    from fnn_torch.models.config import mf_crossings

    n = AUVNetConfig()
    io, od = mf_crossings(n.distance_centres, n.distance_sigmas)
    assert (io, od) == (pytest.approx(0.755 / 0.85), pytest.approx(0.856 / 0.47))
    net = model.nets["speed"]
    x = torch.full((2, 5), 2.0)
    x[0, 0], x[1, 0] = io, od
    with torch.no_grad():
        mu = net.memberships(x)[:, 0, :3]
    assert float(mu[0, 0]) == pytest.approx(float(mu[0, 1]), rel=1e-5)
    assert float(mu[0, 0]) == pytest.approx(0.2506, abs=1e-4)
    assert float(mu[1, 1]) == pytest.approx(float(mu[1, 2]), rel=1e-5)
    assert float(mu[1, 1]) == pytest.approx(0.1088, abs=1e-4)


def test_distance_features_per_row_speed(model):
    got = model.distance_features(t32([[12.0, 3.0, 50.0, 0.0, 1.5]] * 2), t32([[4.0], [0.0]])).numpy()
    want = [[12.0 / S_C_TOP, 3.0 / S_C_TOP, 2.0, 0.0, 1.5 / S_C_TOP], [1.0 + 9.0 / 47.0, 1.0, 2.0, 0.0, 0.5]]
    assert got == pytest.approx(np.array(want), abs=1e-5)


@pytest.mark.parametrize(("a", "wrapped"), [
    (350.0, -10.0), (-10.0, -10.0), (190.0, -170.0), (180.0, 180.0), (-180.0, 180.0), (540.0, 180.0),
    (-190.0, 170.0), (725.0, 5.0), (0.0, 0.0), (math.nan, 0.0), (math.inf, 0.0),
])
def test_wrap(a, wrapped):
    assert AUVController.wrap(t32([a])).item() == pytest.approx(wrapped, abs=1e-4)


@given(st.floats(-1e4, 1e4, width=32))
def test_wrap_law(a):
    w = AUVController.wrap(t32([a])).item()
    assert -180.0 < w <= 180.0
    assert math.remainder(w - a, 360.0) == pytest.approx(0.0, abs=1e-2)


def test_features_route_the_inputs(model):
    sonar = [[0.0, 3.0, 6.0, 9.0, 12.0]]
    f = model.features(t32(sonar), t32([[350.0, -20.0]]), t32([[0.0]]))  # S_c(0) = 3 m
    u = [0.0, 1.0, 1 + 3 / 47, 1 + 6 / 47, 1 + 9 / 47]
    assert f["heading"].numpy() == pytest.approx(np.array([[u[0], u[1], u[2], -10.0]]), abs=1e-5)
    assert f["pitch"].numpy() == pytest.approx(np.array([[u[2], u[3], u[4], -20.0]]), abs=1e-5)
    assert f["speed"].numpy() == pytest.approx(np.array([u]), abs=1e-5)


# --- the untrained controller is the expert fuzzy controller --------------------------------------------------


def test_open_water_at_the_angle_centres(model):
    """No echo (u = 2, the D centre) and T_H / T_V at each centre: H, P near the open-water rules' levels."""
    ang = np.array(ANGLE_CENTRES)
    out = command(model, np.full((7, 5), D), np.c_[ang, ang])
    levels = np.array([-10.0, -10.0, -5.0, 0.0, 5.0, 10.0, 10.0])  # TRR TRR TR TF TL TLL TLL
    assert out[:, 0] == pytest.approx(levels, abs=0.5)
    assert out[:, 1] == pytest.approx(levels, abs=0.5)  # TDD TDD TD TZO TU TTU TTU
    assert (np.diff(out[:, 0]) >= -1e-5).all()  # turns monotonically towards the goal
    assert np.sign(out[[0, 1, 2, 4, 5, 6], 0]).tolist() == [-1, -1, -1, 1, 1, 1]
    assert out[:, 2] == pytest.approx(4.0, abs=0.05)  # FB


@pytest.mark.parametrize(("sonar_u", "h", "p", "v"), [
    # readings at the MF centres on the u axis (I 0.3, O 1.4, D 2.0); T_H = T_V = 0
    ((2.0, 2.0, 0.3, 2.0, 2.0), 10.0, 10.0, 1.0),  # obstacle ahead inside S_c: TLL / TTU, LS
    ((0.3, 2.0, 2.0, 2.0, 2.0), -5.0, 0.0, 2.0),  # close on the left: TR, LB
    ((2.0, 0.3, 2.0, 2.0, 2.0), 5.0, 0.0, 2.0),  # close on the right: TL
    ((2.0, 2.0, 2.0, 0.3, 2.0), 0.0, -5.0, 2.0),  # close above: TD
    ((2.0, 2.0, 2.0, 2.0, 0.3), 0.0, 5.0, 2.0),  # close below: TU
    ((2.0, 2.0, 1.4, 2.0, 2.0), 5.0, 5.0, 3.0),  # obstacle ahead beyond S_c: TL / TU, FS
    ((0.3,) * 5, 10.0, 10.0, 0.0),  # boxed in: TLL, TTU, ZO
])
def test_expert_at_rule_centres(model, sonar_u, h, p, v):
    """Gaussian MFs overlap, so outputs are near, not at, the level: speed within 0.1, angles within 2 deg."""
    s_c = 2.0 / math.radians(10.0) + 3.0  # speed 2 m/s
    d = [x * s_c if x < 1 else s_c + (x - 1) * (D - s_c) for x in sonar_u]
    out = command(model, d, speed=2.0)
    assert out[2] == pytest.approx(v, abs=0.1)
    assert out[0] == pytest.approx(h, abs=2.0)
    assert out[1] == pytest.approx(p, abs=2.0)
    for got, level in zip(out[:2], (h, p), strict=True):  # the side it turns to is exact; no turn stays small
        assert np.sign(got) == np.sign(level) if level else abs(got) < 0.5


def test_order_one_expert_is_the_same_controller(spec, model):
    tsk = AUVController(parse_rule_bases(spec, tuple(NETWORKS)), VehicleParams(stop_envelope=False),
                        net=AUVNetConfig(order=1, monotone_speed=False)).eval()
    rng = np.random.default_rng(0)
    sonar, ang, speed = rng.uniform(0, 60, (64, 5)), rng.uniform(-180, 180, (64, 2)), rng.uniform(0, 4, 64)
    assert command(tsk, sonar, ang, speed) == pytest.approx(command(model, sonar, ang, speed), abs=1e-4)


def test_torch_controller_numpy_contract(model):
    ctrl = TorchController(model)
    sonar, ang, speed = np.full((3, 5), 20.0), np.array([[0.0, 0.0], [45.0, 0.0], [-45.0, 5.0]]), np.ones((3, 1))
    out = ctrl(sonar, ang, speed)
    assert out.dtype == np.float64 and out.shape == (3, 3)
    assert out == pytest.approx(command(model, sonar, ang, speed.ravel()).astype(np.float64))


# --- fail-safes --------------------------------------------------------------------------------------------------


def test_nan_sonar_is_an_obstacle_at_zero(model):
    nan_all = command(model, [math.nan] * 5)
    assert nan_all == pytest.approx(command(model, [0.0] * 5))
    assert nan_all[2] < 0.1  # V near its minimum (rule ZO)
    assert nan_all[0] > 9.0  # and it turns (TLL)
    nan_ahead = command(model, [D, D, math.nan, D, D])
    assert nan_ahead == pytest.approx(command(model, [D, D, 0.0, D, D]))
    assert nan_ahead[2] < 1.5  # slows down (LS) instead of flying at FB into the unknown
    assert command(model, [D] * 5)[2] > 3.9


def test_inf_sonar(model):
    assert command(model, [math.inf] * 5) == pytest.approx(command(model, [D] * 5))
    assert command(model, [D, math.inf, 10.0, D, math.inf], (30.0, 0.0)) == pytest.approx(
        command(model, [D, D, 10.0, D, D], (30.0, 0.0)))
    assert command(model, [-math.inf] * 5) == pytest.approx(command(model, [0.0] * 5))


def test_non_finite_speed_counts_as_top_speed(model):
    sonar = [20.0, 35.0, 24.0, D, 40.0]
    top = command(model, sonar, (10.0, -5.0), speed=4.0)
    assert top != pytest.approx(command(model, sonar, (10.0, -5.0), speed=0.0))  # speed matters here
    for s in (math.nan, math.inf, -math.inf):
        assert command(model, sonar, (10.0, -5.0), speed=s) == pytest.approx(top)


def test_angles_are_wrapped(model):
    sonar = [30.0, D, 40.0, D, 20.0]
    for a, b in ((350.0, -10.0), (190.0, -170.0), (-370.0, -10.0)):
        assert command(model, sonar, (a, a), 3.0) == pytest.approx(command(model, sonar, (b, b), 3.0), abs=1e-4)


finite_or_not = st.floats(width=32, allow_nan=True, allow_infinity=True)


@given(arrays(np.float32, (4, 5), elements=finite_or_not), arrays(np.float32, (4, 2), elements=finite_or_not),
       arrays(np.float32, (4, 1), elements=finite_or_not))
def test_outputs_within_vehicle_limits_for_any_input(model, sonar, target_angle, speed):
    with torch.no_grad():
        out = model(torch.from_numpy(sonar), torch.from_numpy(target_angle), torch.from_numpy(speed)).numpy()
    assert np.isfinite(out).all()
    assert (np.abs(out[:, :2]) <= 10.0).all()
    assert ((out[:, 2] >= 0.0) & (out[:, 2] <= 4.0)).all()


# --- the mirror law -------------------------------------------------------------------------------------------------


def mirror(sonar, ang):
    ms, ma = sonar.copy(), ang.copy()
    ms[:, [0, 1]] = ms[:, [1, 0]]
    ma[:, 0] *= -1.0
    return ms, ma


sonar_readings = st.one_of(st.floats(0.0, 60.0, width=32), st.just(D), st.just(math.inf), st.just(math.nan))


@given(arrays(np.float32, (8, 5), elements=sonar_readings),
       arrays(np.float32, (8, 2), elements=st.floats(-179.0, 179.0, width=32)),  # +-180 wrap to the same -180
       arrays(np.float32, (8, 1), elements=st.floats(0.0, 4.0, width=32)))
def test_mirror_law_exact_residual(model, sonar, ang, speed):
    """H(x) + H(mirror x) = sum_r f_r(x) (w_r + w_m(r)): only the tie-break cells (test_rules) break the law.

    The MFs are mirror symmetric (NB..PB centres and widths symmetric about 0; S1 and S2 share the distance
    MFs), so rule r fires at mirror(x) as its mirror rule m(r) fires at x. P does not see S1, S2, T_H and V's
    table is left-right symmetric, so both are unchanged.
    """
    net = model.nets["heading"]
    table = net.rule_table.numpy()
    index = {tuple(r): k for k, r in enumerate(table)}
    m_of = np.array([index[(r[1], r[0], r[2], 6 - r[3])] for r in table])
    w = net.w.detach().numpy()[:, 0]
    ms, ma = mirror(sonar, ang)
    a, b = command(model, sonar, ang, speed), command(model, ms, ma, speed)
    with torch.no_grad():
        f = net.firing(model.features(t32(sonar), t32(ang), t32(speed))["heading"]).double().numpy()  # (8, 189)
    residual = f @ (w + w[m_of])
    assert a[:, 0] + b[:, 0] == pytest.approx(residual, abs=1e-3)
    assert a[:, 1] == pytest.approx(b[:, 1], abs=1e-5)
    assert a[:, 2] == pytest.approx(b[:, 2], abs=1e-4)


@given(arrays(np.float32, (8, 3), elements=st.floats(0.0, 60.0, width=32)),
       arrays(np.float32, (8, 2), elements=st.floats(30.0, 179.0, width=32)),
       arrays(np.float32, (8, 1), elements=st.floats(0.0, 4.0, width=32)),
       st.booleans())
def test_mirror_law_away_from_tie_breaks(model, s345, ang, speed, left):
    """No echo on the sides and the goal >= 30 deg off the nose: the mirror image negates H to 1e-3 deg."""
    sonar = np.c_[np.full((8, 2), D, dtype=np.float32), s345]
    ang = ang if left else -ang
    ms, ma = mirror(sonar, ang)
    a, b = command(model, sonar, ang, speed), command(model, ms, ma, speed)
    assert a[:, 0] == pytest.approx(-b[:, 0], abs=1e-3)
    assert a[:, 2] == pytest.approx(b[:, 2], abs=1e-4)


def test_mirror_law_fails_only_on_the_tie_breaks(model):
    """Measured: where the tie-break cells fire, the expert turns left in both images (a documented choice)."""
    boxed = np.full((1, 5), 1.0, dtype=np.float32)  # every beam well inside S_c
    ang = np.array([[20.0, 0.0]], dtype=np.float32)
    ms, ma = mirror(boxed, ang)
    assert command(model, boxed, ang)[0] > 9.0
    assert command(model, ms, ma)[0] > 9.0
    ahead = np.array([[D, D, 10.0, D, D]], dtype=np.float32)  # obstacle dead ahead, goal dead ahead
    assert command(model, ahead, [[0.0, 0.0]])[0] > 5.0  # picks the left instead of H = 0 into the obstacle


# --- bad rule bases for the vehicle or the network ----------------------------------------------------------------


def test_levels_beyond_vehicle_limits(spec):
    rbs = parse_rule_bases(spec, tuple(NETWORKS))
    with pytest.raises(RuleError, match=r"output level TLL = 10.0 lies outside the vehicle's limits \[-5, 5\] "
                                        r"for the heading network"):
        AUVController(rbs, VehicleParams(max_heading_rate_dps=5.0))
    with pytest.raises(RuleError, match=r"output level FB = 4.0 lies outside .* \[0, 3\] for the speed network"):
        AUVController(rbs, VehicleParams(max_speed_mps=3.0))
    AUVController(rbs, VehicleParams(max_heading_rate_dps=5.0, dt_s=2.0))  # 10 deg per 2 s period: fine


def test_wrong_inputs(spec):
    bad = yaml.safe_load(yaml.safe_dump(spec))
    bad["heading"]["inputs"] = {"S2": ["I", "O", "D"], **{k: v for k, v in bad["heading"]["inputs"].items()
                                                           if k != "S2"}}
    with pytest.raises(RuleError, match=r"for the heading network must have inputs \['S1', 'S2', 'S3', 'T_H'\] "
                                        r"in this order, got \['S2', 'S1', 'S3', 'T_H'\]"):
        AUVController(parse_rule_bases(bad, tuple(NETWORKS)))
    rbs = parse_rule_bases(spec, tuple(NETWORKS))
    with pytest.raises(RuleError, match="no rule base for the pitch network"):
        AUVController({k: v for k, v in rbs.items() if k != "pitch"})
    swapped = {**rbs, "pitch": rbs["heading"]}
    with pytest.raises(RuleError, match="pitch network must have inputs"):
        AUVController(swapped)


def test_mf_count_mismatch(spec):
    rbs = parse_rule_bases(spec, tuple(NETWORKS))
    net = AUVNetConfig(distance_centres=(0.3, 2.0), distance_sigmas=(0.5, 0.2))
    with pytest.raises(RuleError, match=r"input S1 has 3 labels \['I', 'O', 'D'\] but the network config has 2 MFs"):
        AUVController(rbs, net=net)
    with pytest.raises(ValueError, match="distance_centres and distance_sigmas need the same number"):
        AUVNetConfig(distance_centres=(0.3, 2.0))


@given(st.lists(st.floats(0.0, 50.0), min_size=5, max_size=5), st.floats(0.0, 1.0),
       st.floats(-180.0, 180.0), st.floats(0.0, 4.0))
def test_a_closer_forward_obstacle_never_raises_the_expert_speed(sonar, closer, t_h, speed):
    model = EXPERT_MODEL
    near = list(sonar)
    near[2] = sonar[2] * closer
    with torch.no_grad():
        v = model(torch.tensor([sonar, near]), torch.tensor([[t_h, 0.0]] * 2), torch.tensor([[speed]] * 2))[:, 2]
    assert v[1] <= v[0] + 1e-4
