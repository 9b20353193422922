"""The contract's input math is defined once (fnn_torch.contract): hand-computed cases, numpy = torch, and the
torch model, the compact graph run by onnxruntime and the numpy reference agreeing on any input, for every
membership-function family."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fnn_torch import contract
from fnn_torch.contract import CONTRACT_V2
from fnn_torch.export.graph import CompactController
from fnn_torch.export.onnx import export_controller
from fnn_torch.export.reference import NumpyGraph
from fnn_torch.models import mf
from fnn_torch.models.auv import AUVController, AUVNetConfig
from fnn_torch.rules import parse_rule_bases
from fnn_torch.runtime import OnnxController
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.track import horizontal_target_angle

RULES = yaml.safe_load((Path(__file__).parents[1] / "configs/rule_base/expert.yaml").read_text())
D = 50.0
S_C_TOP = 4.0 / math.radians(10.0) + 3.0  # eq. 7 at 4 m/s with omega_max = 10 deg/s and l = 3 m: 25.918 m


def both(fn, *args):
    """fn on numpy arrays and on torch tensors; the two answers, as numpy."""
    a = fn(*[np.asarray(x, dtype=np.float64) if isinstance(x, list) else x for x in args])
    t = fn(*[torch.tensor(x, dtype=torch.float64) if isinstance(x, list) else x for x in args])
    assert isinstance(t, torch.Tensor)
    return np.asarray(a), t.numpy()


def test_clean_sonar_hand_computed():
    for got in both(contract.clean_sonar, [math.nan, -math.inf, math.inf, -3.0, 60.0, 12.5], D):
        assert got.tolist() == [0.0, 0.0, 50.0, 0.0, 50.0, 12.5]


def test_clean_speed_hand_computed():
    for got in both(contract.clean_speed, [math.nan, math.inf, -math.inf, -1.0, 9.0, 2.5], 0.0, 4.0):
        assert got.tolist() == [4.0, 4.0, 4.0, 0.0, 4.0, 2.5]  # every non-finite speed is the top speed


def test_limit_distance_and_feature_hand_computed():
    for s_c in both(contract.limit_distance, [0.0, 4.0], 10.0, 3.0):
        assert s_c == pytest.approx([3.0, S_C_TOP])
    s_c = np.array([[S_C_TOP]])
    u = contract.distance_feature(np.array([[0.0, 12.0, S_C_TOP, 40.0, D]]), s_c, D)
    assert u[0] == pytest.approx([0.0, 12.0 / S_C_TOP, 1.0, 1.0 + (40.0 - S_C_TOP) / (D - S_C_TOP), 2.0])


def test_limit_below_range_is_refused_with_the_numbers():
    assert contract.check_limit_below_range(4.0, 10.0, 3.0, D, "x") == pytest.approx(S_C_TOP)
    with pytest.raises(ValueError, match=r"x: .*S_c\(9 m/s\) = 54.6 m reaches the sonar range D = 50"):
        contract.check_limit_below_range(9.0, 10.0, 3.0, D, "x")


def test_wrap_convention_is_minus_180_exclusive_to_180_inclusive():
    for got in both(contract.clean_angle, [180.0, -180.0, 540.0, -540.0, 190.0, -190.0, 725.0, math.nan, math.inf]):
        assert got == pytest.approx([180.0, 180.0, 180.0, 180.0, -170.0, 170.0, 5.0, 0.0, 0.0])
    assert float(contract.wrap(np.array(-np.pi), np.pi)) == np.pi


@given(st.floats(-1e6, 1e6))
def test_wrap_law(a):
    w = float(contract.wrap_deg(np.array(a)))
    assert -180.0 < w <= 180.0
    assert math.remainder(w - a, 360.0) == pytest.approx(0.0, abs=1e-6)


@settings(max_examples=80)
@given(st.integers(1, 9).flatmap(lambda n: st.tuples(
    arrays(np.float32, (n, 5), elements=st.one_of(st.floats(-10.0, 70.0, width=32), special)),
    arrays(np.float32, (n, 2), elements=angles), arrays(np.float32, (n, 1), elements=speeds))))
def test_the_graphs_arrangement_of_the_inputs_is_the_contracts_features(inputs):
    """The exported graph cleans the inputs in its own order (``CompactController.features``: one Concat, one
    Where, one Min, one Max, one Gemm, one Div, one Clip): on any input, non-finite ones included, its
    quotients read out as [u - 1, T] of ``contract.features``, and a beam lies off the stop path exactly where its
    clean range (``contract.clean_sonar``) exceeds the reach."""
    graph = CompactController(AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams()))
    u, a = contract.features(*(x.astype(np.float64) for x in inputs), D, 0.0, 4.0, 10.0, 3.0)
    with torch.no_grad():
        q, beyond, _ = graph.features(*(torch.from_numpy(x) for x in inputs))
        f = q @ graph.readout
    assert np.isfinite(f.numpy()).all() and (q.abs() <= 1.0).all()
    assert f.numpy() == pytest.approx(np.concatenate([u - 1.0, a, np.ones((len(u), 1))], axis=1), abs=2e-5)
    d = contract.clean_sonar(inputs[0].astype(np.float32), D)  # off the path exactly where d exceeds the reach
    reach = np.float32(contract.stop_beams("path", 30.0, 2.0, 4.5)[1])  # the default path: 2 m wide, 4.5 m high
    assert np.array_equal(beyond.numpy() > 0.0, d > reach)
    assert (beyond.numpy()[d > reach] > 1e20).all()  # far above every g (<= 20.25 here)


@pytest.mark.parametrize("beams, width, height", [("path", 2.0, 4.5), ("path", 0.5, 0.5), ("path", 3.0, 1.0),
                                                   ("all", 2.0, 4.5), ("forward", 0.0, 0.0)])
def test_the_graphs_nearest_echo_is_the_contracts_for_every_rule_of_the_beams(beams, width, height):
    """The graph's least max(g, 2^100 (d - reach)) over the beams is g of ``contract.nearest_echo`` (within the
    root's clip), for each ``stop_beams`` rule and path width and height, on readings that include NaN, +-inf
    and echoes at the path's edges and one float32 step either side of them."""
    vehicle = VehicleParams(stop_beams=beams, stop_width_m=width, stop_height_m=height)
    graph = CompactController(AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), vehicle))
    rng = np.random.default_rng(5)
    sonar = rng.uniform(-5.0, 60.0, (4000, 5)).astype(np.float32)
    reach = np.float32([width / math.sin(math.radians(30.0)), height / math.sin(math.radians(30.0))])
    edge = np.concatenate([reach, np.nextafter(reach, np.float32(0)), np.nextafter(reach, np.float32(99))])
    at_edge = rng.random(sonar.shape) < 0.3
    sonar[at_edge] = rng.choice(edge, size=int(at_edge.sum()))
    sonar[rng.random(sonar.shape) < 0.05] = np.nan
    sonar[rng.random(sonar.shape) < 0.05] = np.inf
    with torch.no_grad():
        _, beyond, g = graph.features(torch.from_numpy(sonar), torch.zeros(4000, 2), torch.full((4000, 1), 2.0))
        got = torch.clamp(torch.maximum(g, beyond).amin(dim=1), graph.g_min, graph.g_max).numpy()
    accel, dt, margin = vehicle.max_accel_mps2, vehicle.dt_s, vehicle.stop_margin_m
    near = contract.nearest_echo(sonar.astype(np.float64), D, beams, 30.0, width, height)[:, 0]
    want = np.clip(2.0 * accel * (near - margin) + (accel * dt) ** 2, graph.g_min, graph.g_max)
    assert got == pytest.approx(want, abs=1e-4)


@settings(max_examples=300)
@given(st.floats(-1e8, 1e8, width=32))
def test_the_graph_wraps_any_angle_into_range_as_the_contract_does(a):
    """Any float32 angle reads as its wrap into [-180, 180]: the contract's value, or at a boundary a value
    one float32 rounding of a / 360 from it (both within |a| * 1e-7 deg of each other on the circle)."""
    graph = CompactController(AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams()))
    with torch.no_grad():
        q = graph.features(torch.full((1, 5), 30.0), torch.tensor([[a, -a]]), torch.full((1, 1), 2.0))[0]
        t = float((q @ graph.readout)[0, 5])
    assert -180.0 <= t <= 180.0
    want = float(contract.wrap_deg(np.array(a, dtype=np.float64)))
    assert abs(math.remainder(t - want, 360.0)) <= 1e-7 * abs(a) + 1e-4


def test_the_graphs_arrangement_hand_computed():
    graph = CompactController(AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams()))
    sonar = torch.tensor([[math.nan, -math.inf, math.inf, 12.0, S_C_TOP]])
    for target, wrapped in (([math.inf, -180.0], [0.0, 180.0]), ([180.0, 540.0], [180.0, 180.0]),
                            ([-540.0, -179.99998474], [180.0, 180.0]), ([725.0, -math.inf], [5.0, 0.0]),
                            ([-725.0, 3.6e6 + 20.0], [-5.0, 20.0])):
        with torch.no_grad():
            f = graph.features(sonar, torch.tensor([target]), torch.tensor([[math.nan]]))[0] @ graph.readout
        assert f[0].tolist() == pytest.approx([-1.0, -1.0, 1.0, 12.0 / S_C_TOP - 1.0, 0.0, *wrapped, 1.0], abs=1e-6)
    # the largest finite angles wrap (to float32's precision at 1e38 degrees: anywhere) and stay in range
    huge = torch.tensor([[3.4e38, -3.4e38], [1e12, -2.4e38]])
    with torch.no_grad():
        f = graph.features(torch.full((2, 5), 30.0), huge, torch.full((2, 1), 2.0))[0] @ graph.readout
    assert torch.isfinite(f).all() and (f[:, 5:7].abs() <= 180.0).all()


@pytest.mark.parametrize("accel, dt", [(1.1816481526743587, 1.1379720069352277), (1.0, 1.97796996632223),
                                       (2.9650944525474903, 1.0), (0.5, 1.0), (0.37, 1.3)])
def test_the_envelopes_speed_stays_within_zero_and_the_limit_in_float32(accel, dt, tmp_path):
    """The exported ceiling is r - a dt with r = sqrt(g) clipped to bounds chosen in float32: on an echo at
    0 m (and a NaN) the speed onnxruntime computes is 0, never a rounding below it, and in open water the
    limit, never above it. With g_min = (a dt)^2 the first three pairs gave -1.2e-7 m/s or so. (torch's CPU
    sqrt is not correctly rounded, onnxruntime's is: the bounds hold for the file, which is what flies.)"""
    vehicle = VehicleParams(max_accel_mps2=accel, dt_s=dt)
    model = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), vehicle)
    with torch.no_grad():
        model.nets["speed"].w.mul_(2.0)  # every speed rule asks for more than the limit: the ceiling binds
    ctrl = OnnxController.load(export_controller(model, tmp_path / "c.onnx", contract=CONTRACT_V2)["path"])
    sonar = np.array([[0.0] * 5, [D] * 5, [np.nan] * 5], dtype=np.float32)
    v = ctrl.step(sonar, np.zeros((3, 2)), np.full((3, 1), 4.0), np.full((3, 1), 30.0))[:, 2]
    assert v[0] == 0.0 and v[2] == 0.0 and v[1] == np.float32(vehicle.max_speed_mps)


def test_a_floor_of_zero_metres_reads_no_altitude_as_below_it():
    """At min_altitude_m = 0 the floor is off for every reading but a negative one (NaN reads as 0 m)."""
    lo, lift = [-10.0, -10.0, 0.0], [0.0, 10.0, 0.0]
    for got in both(contract.command_floor, lo, lift, [[math.nan], [0.0], [math.inf], [-math.inf], [-0.5]], 0.0):
        assert got[:, 1].tolist() == [-10.0, -10.0, -10.0, 0.0, 0.0]


def test_each_network_is_normalised_by_its_own_rules_and_the_firing_floor_changes_nothing_inside():
    """The graph lays the three networks' 189 + 189 + 243 rules side by side and divides each network's
    weighted sum by its own firing sum; over the whole input space of the expert networks (ranges in [0, D],
    angles in (-180, 180]) some rule of each fires far above the floor, so the graph's normalised firing
    strengths are the exact softmax of each network's log firing."""
    from fnn_torch.export.graph import LOG_FIRING_FLOOR

    model = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams())
    graph = CompactController(model)
    rules = [inc.shape[1] for inc in graph.incidence]
    assert rules == [189, 189, 243] and graph.w.shape == (sum(rules), 6)
    rng = np.random.default_rng(0)
    f = torch.from_numpy(np.concatenate([rng.uniform(-1, 1, (2000, 5)), rng.uniform(-180, 180, (2000, 2)),
                                         np.ones((2000, 1))], 1).astype(np.float32))
    z = f @ graph.p
    log_firing = (z * z) @ graph.neg_incidence
    firing = torch.exp(torch.clamp(log_firing, min=LOG_FIRING_FLOOR))
    for k, part in enumerate(torch.split(log_firing, rules, dim=1)):
        assert (part.amax(dim=1) > -60.0).all()  # the floor is far below each network's strongest rule
        ours = torch.split(firing, rules, dim=1)[k]
        assert torch.allclose(ours / ours.sum(dim=1, keepdim=True), torch.softmax(part, dim=1), atol=1e-6)


def test_far_from_every_rule_a_network_averages_its_consequents_rather_than_divide_zero_by_zero():
    """A network whose every rule fires below the floor (here: widths shrunk so that no rule reaches an
    input) answers the mean of its consequents, finite, where an unfloored exp would give 0 / 0."""
    model = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams())
    graph = CompactController(model)
    with torch.no_grad():
        graph.p[:7] *= 1e3  # every unit 1000 times narrower: z^2 ~ 1e6 off a centre
        graph.p_graph.copy_(graph.readout @ graph.p)
        command = graph(torch.full((1, 5), 37.0), torch.tensor([[33.0, -71.0]]), torch.tensor([[2.0]]))
    assert torch.isfinite(command).all()
    means = [float(w.mean()) for w in graph.consequents]
    assert command[0].tolist() == pytest.approx([min(max(m, lo), hi) for m, lo, hi in
                                                 zip(means, graph.lo.tolist(), graph.hi.tolist(), strict=True)],
                                                abs=1e-4)


# ---- the three implementations of the graph's math agree ----------------------------------------------------

@pytest.fixture(scope="module", params=sorted(mf.FAMILIES))
def three(tmp_path_factory, request):
    """The torch model (perturbed, so no special point) of each membership-function family, its ONNX file in
    onnxruntime, the numpy reference."""
    net = AUVNetConfig(mf=request.param, monotone_speed=request.param != "gbell")  # tests/test_mf.py: ORDERED
    model = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams(), net=net)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g) * p.abs().mean())
    path = tmp_path_factory.mktemp("contract") / "controller.onnx"
    export_controller(model, path, run="test-contract", contract=CONTRACT_V2)  # the networks' graph, stateless
    return model.eval(), OnnxController.load(path), NumpyGraph(CompactController(model))


def float32s(*values: float) -> list[float]:
    """The values as float32 holds them: hypothesis refuses an element its array's dtype cannot represent."""
    return [float(np.float32(v)) for v in values]


special = st.sampled_from(float32s(math.nan, math.inf, -math.inf, 0.0, -5.0, D, 80.0, S_C_TOP, 3.0))
ranges = st.one_of(st.floats(0.0, 60.0, width=32), special)
angles = st.one_of(st.floats(-720.0, 720.0, width=32), st.sampled_from([math.nan, math.inf, -math.inf, 180.0,
                                                                          -180.0, 540.0]))
speeds = st.one_of(st.floats(-1.0, 5.0, width=32), st.sampled_from([math.nan, math.inf, -math.inf]))
FLOOR = VehicleParams().min_altitude_m
altitudes = st.one_of(st.floats(-2.0, 20.0, width=32), st.sampled_from(float32s(math.nan, math.inf, -math.inf, FLOOR)))


@given(st.one_of(ranges, angles, speeds, altitudes))
def test_every_element_these_strategies_draw_is_a_float32(x):
    """The float32 arrays' element strategies draw only values that float32 holds exactly (a newer hypothesis
    refuses any other, e.g. S_C_TOP as a float64 constant)."""
    assert math.isnan(x) or float(np.float32(x)) == x


@settings(max_examples=60)
@given(st.integers(1, 9).flatmap(lambda n: st.tuples(
    arrays(np.float32, (n, 5), elements=ranges), arrays(np.float32, (n, 2), elements=angles),
    arrays(np.float32, (n, 1), elements=speeds), arrays(np.float32, (n, 1), elements=altitudes))))
def test_torch_onnx_and_numpy_agree_on_any_input(three, inputs):
    model, ort, ref = three
    with torch.no_grad():
        want = model(*(torch.from_numpy(a) for a in inputs)).numpy()
    got_ort, got_ref = ort.step(*inputs), ref(*inputs)
    assert np.isfinite(want).all()
    assert np.abs(got_ort - want).max() <= 2e-3  # float32: a feature on a label boundary moves by an ulp
    assert np.abs(got_ref - want).max() <= 2e-3


def test_stop_speed_hand_computed():
    # 10 m ahead, a 3 m margin: V dt + V^2 / 2a = 7 m with a = 0.5 m/s^2, dt = 1 s gives V = sqrt(7.25) - 0.5
    for got in both(contract.stop_speed, [[0.0], [3.0], [10.0], [50.0]], 0.5, 1.0, 3.0):
        assert got[:, 0] == pytest.approx([0.0, 0.0, math.sqrt(7.25) - 0.5, math.sqrt(47.25) - 0.5])
    hi = np.array([10.0, 10.0, 4.0])
    sonar = np.array([[D, D, 10.0, D, D], [D, D, math.nan, D, D], [D, D, D, D, D], [10.0, D, D, D, 40.0],
                      [D, D, D, D, 4.0]])
    forward = contract.command_ceiling(hi, sonar, D, 0.5, 1.0, 3.0, "forward")
    assert forward[:, :2].tolist() == [[10.0, 10.0]] * 5
    assert forward[:, 2] == pytest.approx([math.sqrt(7.25) - 0.5, 0.0, 4.0, 4.0, 4.0])  # NaN reads as 0 m: stop
    for nearest in both(contract.command_ceiling, hi.tolist(), sonar.tolist(), D, 0.5, 1.0, 3.0, "all"):
        assert np.asarray(nearest)[:, 2] == pytest.approx([math.sqrt(7.25) - 0.5, 0.0, 4.0, math.sqrt(7.25) - 0.5,
                                                           math.sqrt(1.25) - 0.5])
    # path: S1's echo at 10 m lies 10 sin 30 = 5 m off the line of travel, outside the 2 m half-width: ignored;
    # S5's at 4 m lies 2 m off it, inside: it counts at 4 cos 30 = 3.46 m ahead
    ahead = 4.0 * math.cos(math.radians(30.0))
    for path in both(contract.command_ceiling, hi.tolist(), sonar.tolist(), D, 0.5, 1.0, 3.0, "path", 30.0, 2.0):
        assert np.asarray(path)[:, 2] == pytest.approx([math.sqrt(7.25) - 0.5, 0.0, 4.0, 4.0,
                                                        math.sqrt(0.25 + (ahead - 3.0)) - 0.5])
    # a path 2 m wide and 4.5 m high: S5's echo at 8 m lies 4 m below the line, inside: it counts at 8 cos 30 =
    # 6.93 m ahead; S1's at 8 m lies 4 m beside it, outside: ignored
    tall = np.array([[D, D, D, D, 8.0], [8.0, D, D, D, D], [D, D, D, 9.0, D], [D, D, D, 9.5, D]])
    near = contract.nearest_echo(tall, D, "path", 30.0, 2.0, 4.5)[:, 0]
    assert near == pytest.approx([8.0 * math.cos(math.radians(30.0)), D, 9.0 * math.cos(math.radians(30.0)), D])
    assert contract.nearest_echo(tall, D, "path", 30.0, 2.0)[:, 0] == pytest.approx([D] * 4)  # no height: the width
    with pytest.raises(ValueError, match="stop_beams must be one of"):
        contract.nearest_echo(sonar, D, "left")


@settings(max_examples=200)
@given(st.floats(0.0, 80.0), st.floats(0.0, 4.0), st.floats(0.1, 2.0), st.floats(0.25, 2.0), st.floats(0.0, 6.0),
       st.lists(st.floats(0.0, 4.0), min_size=80, max_size=80))
def test_the_stop_envelope_stops_the_vehicle_short_of_what_is_ahead(gap, v0, accel, dt, margin, wanted):
    """The law of the envelope: a vehicle flying straight at a static obstacle, whose speed moves towards the
    command within its deceleration limit and which then moves at the new speed (``sim.vehicle.step``), never
    comes closer than the margin (nor, started inside it, any closer than it started), whatever the networks
    ask for, from any state it can still stop from: gap - margin >= v0^2 / 2a - a dt^2 / 2, the base of the
    induction (then the envelope's speed is reachable within one period's deceleration, and after it
    d - margin >= V^2 / 2a holds again)."""
    from hypothesis import assume

    assume(gap - margin >= v0 * v0 / (2 * accel) - accel * dt * dt / 2)
    d, v = gap, v0
    for want in wanted:
        command = min(want, float(contract.stop_speed(np.array([d]), accel, dt, margin)[0]))
        v = min(max(command, v - accel * dt), v + accel * dt)
        d -= v * dt
        assert d >= min(gap, margin) - 1e-9


def test_clean_altitude_and_the_floor_hand_computed():
    for got in both(contract.clean_altitude, [math.nan, -math.inf, math.inf, -1.0, 2.0]):
        assert got.tolist() == [0.0, -math.inf, math.inf, -1.0, 2.0]
    lo, lift = [-10.0, -10.0, 0.0], [0.0, 10.0, 0.0]
    for got in both(contract.command_floor, lo, lift, [[math.nan], [2.9], [3.0], [math.inf], [-math.inf]], 3.0):
        assert got.tolist() == [[-10.0, 0.0, 0.0], [-10.0, 0.0, 0.0], [-10.0, -10.0, 0.0], [-10.0, -10.0, 0.0],
                                [-10.0, 0.0, 0.0]]


@settings(max_examples=60)
@given(st.integers(1, 9).flatmap(lambda n: st.tuples(
    arrays(np.float32, (n, 5), elements=ranges), arrays(np.float32, (n, 2), elements=angles),
    arrays(np.float32, (n, 1), elements=speeds), arrays(np.float32, (n, 1), elements=altitudes))))
def test_the_altitude_floor_law_through_onnx(three, inputs):
    """Below the floor (NaN included) P >= 0 and H, V are untouched; at or above it, the command is the one
    without the altimeter. The file states the floor."""
    _, ort, ref = three
    sonar, target, speed, altitude = inputs
    assert ort.metadata.min_altitude_m == FLOOR
    got = ort.step(*inputs)
    free = ref(sonar, target, speed)  # the same math, no floor
    below = ~(altitude[:, 0] >= FLOOR)  # NaN counts as below
    assert (got[below, 1] >= 0.0).all()
    assert np.abs(got[:, [0, 2]] - free[:, [0, 2]]).max() <= 2e-3
    assert np.abs(got[~below] - free[~below]).max(initial=0.0) <= 2e-3
    assert np.abs(got[below, 1] - np.maximum(free[below, 1], 0.0)).max(initial=0.0) <= 2e-3


def test_goal_astern_reads_the_same_in_the_simulator_and_through_onnx(three):
    model, ort, _ = three
    # goal exactly behind: the simulator's eq. 4 gives +180, and the graph reads -180 and 540 as +180 too
    th = float(horizontal_target_angle(np.zeros((1, 3)), np.array([-100.0, 0.0, 0.0]), 0.0)[0])
    assert th == 180.0
    sonar, speed = np.full((3, 5), D, np.float32), np.full((3, 1), 2.0, np.float32)
    target = np.array([[180.0, 0.0], [-180.0, 0.0], [540.0, 0.0]], np.float32)
    altitude = np.full((3, 1), 40.0, np.float32)
    out = ort.step(sonar, target, speed, altitude)
    assert out[1] == pytest.approx(out[0], abs=1e-6) and out[2] == pytest.approx(out[0], abs=1e-6)
    with torch.no_grad():
        assert model(*(torch.from_numpy(a) for a in (sonar, target, speed, altitude))).numpy() == pytest.approx(
            out, abs=1e-4)
    # +180 is PB (goal to the left): the expert rules turn left, the full 10 deg
    expert = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams())
    with torch.no_grad():
        h = expert(*(torch.from_numpy(a) for a in (sonar, target, speed)))[:, 0]
    assert h.numpy() == pytest.approx([10.0] * 3, abs=0.5)


@pytest.mark.parametrize("net", [{}, {"mirror": ("horizontal", "vertical"), "caution": ("heading", "pitch", "speed")}],
                         ids=["plain", "mirrored and cautious"])
def test_the_numpy_graphs_product_form_is_its_log_domain_form_for_a_population(net):
    """A full-grid rule base (each of the expert's three networks) fires as the product of each input's
    memberships, and in open water (every beam a network reads at D) as its closed form: for a population of 4
    members in blocks and in any order, the same command as the log-domain softmax over the rules on every row to
    1e-12; a rule base that is no grid (one rule short, a rule using two labels of an input) takes the log-domain
    form."""
    from fnn_torch.export import reference

    rng = np.random.default_rng(5)
    rules = parse_rule_bases(RULES, ("heading", "pitch", "speed"))
    g = NumpyGraph(CompactController(AUVController(rules, VehicleParams(), net=AUVNetConfig(**net))))
    assert all(grid is not None for grid in g.grids) and len(g.images) == (3 if net else 0)
    p, n = 4, 60
    k = g.c.shape[1]
    g.set_params(g.c + rng.normal(0, 0.3, (p, k)), np.exp(rng.normal(0, 0.2, (p, k))) / g.inv_sigma,
                 [wk + rng.normal(0, 2.0, (p, wk.shape[1])) for wk in g.w])
    sonar = np.minimum(rng.uniform(0, 70, (n, 5)), D)
    sonar[::3] = D  # open water for every network
    sonar[1::6, :3] = D  # open water for the heading alone
    args = (sonar, rng.uniform(-180, 180, (n, 2)), rng.uniform(0, 4, (n, 1)), rng.uniform(0, 60, (n, 1)))
    closed = ("grids", "open_means", "image_means", "residual_means")
    for member in (np.repeat(np.arange(p), n // p), rng.integers(0, p, n)):
        g.member, kept = member, {name: getattr(g, name) for name in closed}
        fast = g(*args)
        for name in closed:
            setattr(g, name, [None] * len(kept[name]))
        slow = g(*args)
        for name, value in kept.items():
            setattr(g, name, value)
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
        assert np.abs(fast[::3, :2]).max() > 1.0  # the goal angles move the open-water command
    g.member = np.zeros(0, dtype=int)
    assert g(*(a[:0] for a in args)).shape == (0, 3)  # an empty batch, as the log-domain form answers it
    cols, inc = g.select[:g.units[0]], -g.neg_incidence[0]
    assert reference._grid(cols, inc[:, :-1]) is None
    doubled = inc.copy()
    doubled[1, 0] = 1.0  # rule 0 uses two labels of its first input
    assert reference._grid(cols, doubled) is None
