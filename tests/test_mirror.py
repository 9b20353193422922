"""Mirror symmetry by construction (``fnn_torch.models.mirror``, ``net.mirror``): whatever the parameters, the
shipped controller is exactly as mirror-symmetric as the expert rules, in torch, in the numpy graph that
training flies and in the ONNX file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from fnn_torch.contract import CONTRACT_V2
from fnn_torch.export.graph import CompactController
from fnn_torch.export.onnx import export_controller
from fnn_torch.export.reference import NumpyGraph
from fnn_torch.models import mirror
from fnn_torch.models.auv import NETWORKS, AUVController, AUVNetConfig
from fnn_torch.rules import parse_rule_bases
from fnn_torch.runtime import OnnxController
from fnn_torch.sim.vehicle import VehicleParams

RULES = parse_rule_bases(yaml.safe_load((Path(__file__).parents[1] / "configs/rule_base/expert.yaml").read_text()),
                         tuple(NETWORKS))
D = 50.0
ROUNDING = 1e-4  # float32 rounding of commands up to +-20 deg


def model(planes=("horizontal",)) -> AUVController:
    return AUVController(RULES, VehicleParams(), net=AUVNetConfig(mirror=planes)).eval()


def perturbed(planes, seed: int, scale: float = 1.0) -> AUVController:
    """A mirrored model whose every MF and consequent moved far from the expert's, each its own way (S1 and S2
    differently, the angle MFs asymmetrically): what a search could find."""
    m = model(planes)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, net in m.nets.items():
            angle = torch.tensor([i.startswith("T_") for i in NETWORKS[name][0]])[:, None]
            net.membership.c.add_(scale * 0.05 * torch.randn(net.membership.c.shape, generator=gen)
                                  * torch.where(angle, 60.0, 1.0))
            net.membership.sigma_raw.add_(scale * 0.1 * torch.randn(net.membership.sigma_raw.shape, generator=gen))
            net.w.add_(scale * (4.0 if net is not m.nets["speed"] else 0.5) * torch.randn(net.w.shape, generator=gen))
    return m


def inputs(n: int, seed: int):
    rng = np.random.default_rng(seed)
    sonar = rng.uniform(0.0, 55.0, (n, 5)).astype(np.float32)
    sonar[rng.random((n, 5)) < 0.4] = D
    target = rng.uniform(-180.0, 180.0, (n, 2)).astype(np.float32)
    speed = rng.uniform(0.0, 4.0, (n, 1)).astype(np.float32)
    return sonar, target, speed, np.full((n, 1), 100.0, np.float32)


def mirrored(sonar, target, plane):
    (a, b), angle, _, _ = mirror.PLANES[plane]
    beams, col = {"S1": 0, "S2": 1, "S4": 3, "S5": 4}, {"T_H": 0, "T_V": 1}[angle]
    ms, mt = sonar.copy(), target.copy()
    ms[:, [beams[a], beams[b]]] = sonar[:, [beams[b], beams[a]]]
    mt[:, col] = -target[:, col]
    return ms, mt


def test_the_mirror_group_of_each_network():
    """By hand: left-right, H's image reads (S2, S1, S3, -T_H) and is negated, P's inputs are untouched, V's
    image reads (S2, S1, S3, S4, S5); up-down, P's image reads (S3, S5, S4, -T_V) and V is left alone (the
    seabed echo below is its usual state, an echo above is not)."""
    h = mirror.images("heading", NETWORKS["heading"][0], ("horizontal",))
    assert h[1] == mirror.Image((1, 0, 2, 3), (1.0, 1.0, 1.0, -1.0), -1.0)
    assert len(mirror.images("pitch", NETWORKS["pitch"][0], ("horizontal",))) == 1
    v = mirror.images("speed", NETWORKS["speed"][0], ("horizontal", "vertical"))
    assert [g.perm for g in v] == [(0, 1, 2, 3, 4), (1, 0, 2, 3, 4)]
    assert {g.chi for g in v} == {1.0}
    assert len(mirror.images("heading", NETWORKS["heading"][0], ("vertical",))) == 1
    p = mirror.images("pitch", NETWORKS["pitch"][0], ("horizontal", "vertical"))
    assert p[1] == mirror.Image((0, 2, 1, 3), (1.0, 1.0, 1.0, -1.0), -1.0)


def test_the_residual_network_holds_only_the_rule_bases_tie_breaks():
    """r's consequents, by hand: a rule and its mirror image m(r) (S1, S2 swapped, T_H's label l -> 6 - l) keep
    (w_r + w_m(r)) / 2, which is 0 wherever the rule base is antisymmetric; a rule that is its own mirror
    image keeps w_r. The speed rules are symmetric: no residual network."""
    m = model()
    net = m.nets["heading"]
    table = net.rule_table.numpy()
    index = {tuple(r): k for k, r in enumerate(table)}
    m_of = np.array([index[(r[1], r[0], r[2], 6 - r[3])] for r in table])
    w = net.w.detach().double().numpy()[:, 0]
    got = m.residual["heading"].w.detach().double().numpy()[:, 0]
    assert got == pytest.approx((w + w[m_of]) / 2.0, abs=1e-6)
    own = m_of == np.arange(len(table))
    assert got[own] == pytest.approx(w[own], abs=1e-6)
    assert 0 < np.count_nonzero(np.abs(got) > 1e-6) < len(table) // 4  # a few cells, not the table
    assert "speed" not in m.residual and "pitch" not in m.residual


@pytest.mark.parametrize("planes", [("horizontal",), ("horizontal", "vertical")])
def test_the_untrained_mirrored_model_is_the_expert(planes):
    """At the start f_theta = f_e: the equivariant part plus the residual is f_e itself."""
    args = [torch.from_numpy(a) for a in inputs(2000, 1)]
    with torch.no_grad():
        a = model(planes)(*args).numpy()
        b = AUVController(RULES, VehicleParams()).eval()(*args).numpy()
    assert np.abs(a - b).max() < 1e-5


@pytest.fixture(scope="module")
def expert_sums():
    """He(x) + He(mirror x) of the expert rules, left-right and up-down, on the inputs the law is tested on."""
    expert = AUVController(RULES, VehicleParams()).eval()
    sonar, target, speed, alt = inputs(4000, 2)
    out = {}
    with torch.no_grad():
        a = expert(*map(torch.from_numpy, (sonar, target, speed, alt))).numpy()
        for plane, col in (("horizontal", 0), ("vertical", 1)):
            ms, mt = mirrored(sonar, target, plane)
            b = expert(*map(torch.from_numpy, (ms, mt, speed, alt))).numpy()
            out[plane] = np.abs(a[:, col] + b[:, col])
    return (sonar, target, speed, alt), out


def check_law(fly, planes, expert_sums):
    """Pointwise |f(x) + f(mirror x)| <= |f_e(x) + f_e(mirror x)| (to float32 rounding) for the negated command,
    and the commands the mirror keeps unchanged."""
    (sonar, target, speed, alt), sums = expert_sums
    a = fly(sonar, target, speed, alt)
    for plane in planes:
        col, other = (0, 1) if plane == "horizontal" else (1, 0)
        ms, mt = mirrored(sonar, target, plane)
        b = fly(ms, mt, speed, alt)
        assert (np.abs(a[:, col] + b[:, col]) <= sums[plane] + ROUNDING).all(), plane
        if plane == "horizontal":
            assert np.abs(a[:, 2] - b[:, 2]).max() < 1e-5, plane  # V unchanged
        if len(planes) == 1:
            assert np.abs(a[:, other] - b[:, other]).max() < 1e-5, plane  # the other angle command unchanged
    return a


@settings(max_examples=6)
@given(st.integers(0, 2**16), st.sampled_from([("horizontal",), ("horizontal", "vertical")]))
def test_any_parameters_are_exactly_as_symmetric_as_the_expert_in_torch_and_numpy(expert_sums, seed, planes):
    m = perturbed(planes, seed)
    graph = NumpyGraph(CompactController(m))

    def torch_fly(*a):
        with torch.no_grad():
            return m(*map(torch.from_numpy, a)).numpy()

    a = check_law(torch_fly, planes, expert_sums)
    b = check_law(lambda *x: graph(*x), planes, expert_sums)
    assert np.abs(a - b).max() < 1e-4  # the training's math is the model's
    assert np.abs(a[:, :2]).max() > 5.0  # the perturbation moved the commands: the law is not vacuous


@pytest.mark.parametrize("planes", [("horizontal",), ("horizontal", "vertical")])
def test_before_the_limits_the_law_is_an_identity(planes):
    """Each mirrored network's own output (before the command limits), signed: f(x) - chi f(g x) = f_e(x) - chi
    f_e(g x) for the perturbed parameters, to float32 rounding."""
    m, e = perturbed(planes, 11), model(planes)
    sonar, target, speed, _ = inputs(3000, 5)
    for plane in planes:
        ms, mt = mirrored(sonar, target, plane)
        name = mirror.PLANES[plane][2]
        with torch.no_grad():
            f = [net.network(name, net.features(*map(torch.from_numpy, (s_, t_, speed)))[name])[:, 0].numpy()
                 for net in (m, e) for s_, t_ in ((sonar, target), (ms, mt))]
        assert np.abs((f[0] + f[1]) - (f[2] + f[3])).max() < 1e-4, plane
        assert np.abs(f[0] - f[2]).max() > 5.0  # and the networks themselves differ


def test_dead_astern_turns_as_the_learned_network_chooses():
    """The one place the law is stated for the unwrapped mirror: T_H = 180 deg (the goal dead astern) mirrors to
    -180 deg, which the contract wraps back to 180. There the shipped H is (H_theta(180) - H_theta(-180)) / 2 plus
    the expert's (H_e(180) + H_e(-180)) / 2 = 0 with S1 = S2: the learned network's own turn, not the expert
    rules' (+9.73 deg, left). By hand on the untrained model: the expert's turn."""
    sonar = np.full((1, 5), D, np.float32)
    target, speed = np.float32([[180.0, 0.0]]), np.full((1, 1), 2.0, np.float32)
    alt = np.full((1, 1), 100.0, np.float32)
    args = [torch.from_numpy(a) for a in (sonar, target, speed, alt)]
    with torch.no_grad():
        expert = AUVController(RULES, VehicleParams()).eval()(*args).numpy()[0, 0]
        start = model(("horizontal", "vertical"))(*args).numpy()[0, 0]
        m = perturbed(("horizontal", "vertical"), 13)
        got = m(*args).numpy()[0, 0]
        h = m.nets["heading"]
        feats = m.features(*args[:3])["heading"]
        flipped = feats.clone()
        flipped[:, 3] = -180.0
        own = float((h(feats) - h(flipped))[0, 0]) / 2.0
    assert expert == pytest.approx(9.73, abs=0.01) and start == pytest.approx(expert, abs=1e-4)
    assert got == pytest.approx(np.clip(own, -10.0, 10.0), abs=1e-4)


def test_the_onnx_file_is_as_symmetric_as_the_expert(tmp_path, expert_sums):
    planes = ("horizontal", "vertical")
    m = perturbed(planes, 7)
    export_controller(m, tmp_path / "c.onnx", contract=CONTRACT_V2)
    onnx_file = OnnxController.load(tmp_path / "c.onnx")
    check_law(onnx_file, planes, expert_sums)
    astern = np.full((4, 5), 30.0, np.float32), np.float32([[180.0, 0.0], [-180.0, 0.0], [540.0, 180.0], [0.0, -180.0]])
    speed, alt = np.full((4, 1), 2.0, np.float32), np.full((4, 1), 100.0, np.float32)
    with torch.no_grad():
        want = m(*map(torch.from_numpy, (*astern, speed, alt))).numpy()
    assert np.abs(onnx_file(*astern, speed, alt) - want).max() < 1e-4  # dead astern: the file flies the model


def test_a_population_flies_each_member_as_it_flies_alone():
    """The stage flies many parameter sets side by side: each member's mirror images use its own parameters."""
    models = [perturbed(("horizontal",), s) for s in (1, 2, 3)]
    graphs = [NumpyGraph(CompactController(m)) for m in models]
    population = NumpyGraph(CompactController(models[0]))
    population.set_params(np.concatenate([g.c for g in graphs]), np.concatenate([1.0 / g.inv_sigma for g in graphs]),
                          [np.concatenate([g.w[k] for g in graphs]) for k in range(3)])
    sonar, target, speed, alt = inputs(300, 4)
    population.member = np.repeat(np.arange(3), 100)
    together = population(sonar, target, speed, alt)
    for k, g in enumerate(graphs):
        rows = slice(100 * k, 100 * (k + 1))
        assert np.abs(together[rows] - g(sonar[rows], target[rows], speed[rows], alt[rows])).max() < 1e-9


def test_bad_mirror_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="diagonal"):
        AUVNetConfig(mirror=("diagonal",))
    with pytest.raises(ValueError, match="mirror images"):
        AUVNetConfig(mirror=("horizontal",), angle_centres=(-90.0, -30.0, -10.0, 0.0, 10.0, 30.0, 80.0))
    with pytest.raises(ValueError, match="order 0"):
        AUVNetConfig(mirror=("horizontal",), order=1, monotone_speed=False)
