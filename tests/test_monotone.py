"""Monotone networks: isotonic projection by hand, the cone laws, and trained networks that keep the law.

The law of the speed network: a closer obstacle on any sonar never raises the commanded speed. It is
guaranteed by construction (``FNNConfig.monotone``), so it must hold after training on data that breaks it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fnn_torch.models import FNNConfig, FuzzyNeuralNetwork
from fnn_torch.models import monotone as mono
from fnn_torch.models.auv import AUVController, AUVNetConfig
from fnn_torch.rules import parse_rule_bases
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.training.fit import FitConfig, fit

EXPERT = Path(__file__).resolve().parents[1] / "configs" / "rule_base" / "expert.yaml"


def test_isotonic_by_hand():
    np.testing.assert_allclose(mono.isotonic(np.array([3.0, 1.0, 2.0]), 0), [2.0, 2.0, 2.0])
    np.testing.assert_allclose(mono.isotonic(np.array([1.0, 3.0, 2.0, 4.0]), 0), [1.0, 2.5, 2.5, 4.0])
    np.testing.assert_allclose(mono.isotonic(np.array([[0.0, 5.0], [1.0, 0.0]]), 1), [[0.0, 5.0], [0.5, 0.5]])
    np.testing.assert_allclose(mono.project(np.array([3.0, 1.0, 2.0]), (-1,)), [3.0, 1.5, 1.5])  # non-increasing


def test_minorant_by_hand():
    g = np.array([[3.0, 1.0, 2.0], [0.0, 4.0, 5.0]])
    np.testing.assert_allclose(mono.minorant(g, (1, 1)), [[0.0, 1.0, 2.0], [0.0, 4.0, 5.0]])
    np.testing.assert_allclose(mono.minorant(g, (0, -1)), [[3.0, 1.0, 1.0], [0.0, 0.0, 0.0]])


def is_monotone(g, signs, tol=0.0) -> bool:
    for i, s in enumerate(signs):
        if s:
            d = np.diff(g, axis=i) * s
            if d.min(initial=0.0) < -tol:
                return False
    return True


GRIDS = arrays(np.float64, (3, 3, 2), elements=st.floats(-5.0, 5.0))


@settings(max_examples=80, deadline=None)
@given(GRIDS, st.sampled_from([(1, 1, 0), (1, -1, 0), (0, 1, 0), (-1, 0, 0)]))
def test_projection_laws(g, signs):
    """The projection is (nearly) in the cone, no farther than the minorant, and the identity on the cone."""
    p = mono.project(g, signs, sweeps=60)
    assert is_monotone(p, signs, tol=1e-6)
    low = mono.minorant(g, signs)
    assert is_monotone(low, signs) and np.all(low <= g)
    assert np.linalg.norm(p - g) <= np.linalg.norm(low - g) + 1e-6
    np.testing.assert_allclose(mono.project(low, signs, sweeps=60), low, atol=1e-9)
    np.testing.assert_array_equal(mono.minorant(low, signs), low)


def test_monotone_least_squares_is_the_isotonic_fit_when_the_gram_is_the_identity():
    target = np.array([[3.0], [1.0], [2.0]])
    w = mono.monotone_lstsq(np.eye(3), target, (3, 1), (1,), iterations=50)
    np.testing.assert_allclose(w, [[2.0], [2.0], [2.0]], atol=1e-6)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"monotone": (1,)}, r"one of -1, 0, \+1 per input \(2\)"),
    ({"monotone": (2, 0)}, r"one of -1, 0, \+1"),
    ({"monotone": (1, 0), "order": 1}, "order 0"),
    ({"monotone": (1, 0), "rules": ((0, 0), (1, 1))}, "full rule grid"),
    ({"monotone": (1, 0), "centres": ((1.0, 0.5, 0.0), (0.0, 0.5, 1.0))}, "strictly increasing centres"),
])
def test_bad_monotone_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FNNConfig(n_mfs=(3, 3), ranges=((0.0, 1.0), (0.0, 1.0)), **kwargs)


def test_tsk_with_a_monotone_speed_network_is_refused_with_the_way_out():
    with pytest.raises(ValueError, match="monotone_speed=false"):
        AUVNetConfig(order=1)
    AUVNetConfig(order=1, monotone_speed=False)


@pytest.fixture(scope="module", params=[("hybrid", 1), ("adam", 1), ("gd", -1), ("hybrid", -1)])
def fitted(request):
    """A 2-input net, monotone in x0 only (rising, or falling), fitted to a target that falls and rises in x0."""
    method, sign = request.param
    torch.manual_seed(0)
    x = torch.rand(2000, 2)
    y = torch.sin(6.0 * x[:, 0]) + x[:, 1]
    net = FuzzyNeuralNetwork(n_mfs=(4, 3), ranges=((0.0, 1.0), (0.0, 1.0)), monotone=(sign, 0))
    free = FuzzyNeuralNetwork(n_mfs=(4, 3), ranges=((0.0, 1.0), (0.0, 1.0)))
    cfg = FitConfig(method=method, epochs=25, batch_size=256, lr_w=0.05, lr_c=0.01, lr_sigma=0.01)
    fit(net, x, y, config=cfg)
    r_free = fit(free, x, y, config=cfg)
    return net, free, r_free, sign


def test_a_monotone_fit_keeps_the_law_where_the_data_breaks_it(fitted):
    net, free, r_free, sign = fitted
    assert net.monotone_violation() == 0.0
    grid = torch.linspace(0.0, 1.0, 201)
    for x1 in (0.0, 0.3, 0.9):
        with torch.no_grad():
            out = net(torch.stack([grid, torch.full_like(grid, x1)], dim=1))[:, 0]
        assert float(torch.diff(out * sign).min()) >= -1e-5
    # the unconstrained net follows the data, which rises and falls in x0 (so the law is not trivially true):
    # along x0 it climbs by more than 0.5 to its peak and falls by more than 0.5 after it (plain gradient
    # descent gets there slowest: a validation loss of 0.10 after 25 epochs, against < 0.001 for the others)
    with torch.no_grad():
        out = free(torch.stack([grid, torch.full_like(grid, 0.3)], dim=1))[:, 0]
    peak = int(out.argmax())
    assert float(out[peak] - out[:peak + 1].min()) > 0.5 and float(out[peak] - out[peak:].min()) > 0.5
    assert r_free.best_val_loss < 0.2


def test_the_mf_order_check_is_the_same_for_a_falling_input():
    """Centres (5, 6) beyond the range [0, 1] with widths (1, 1.2): the upper MF's share of the firing falls
    over the range, so neither a rising nor a falling w gives a monotone output: both signs are refused."""
    for sign in (1, -1):
        net = FuzzyNeuralNetwork(n_mfs=(2,), ranges=((0.0, 1.0),), centres=((5.0, 6.0),), sigmas=((1.0, 1.2),),
                                 monotone=(sign,))
        assert net.monotone_violation() > 0


def adversarial_speed(net: AUVNetConfig | None = None) -> AUVController:
    """The AUV speed network fitted to a speed that RISES as the forward obstacle closes in."""
    model = AUVController(parse_rule_bases(yaml.safe_load(EXPERT.read_text()), ("heading", "pitch", "speed")),
                          VehicleParams(stop_envelope=False), net=net)  # the network's own speed, uncapped
    rng = np.random.default_rng(0)
    sonar = torch.tensor(rng.uniform(0.0, 50.0, (4000, 5)), dtype=torch.float32)
    speed = torch.tensor(rng.uniform(0.0, 4.0, (4000, 1)), dtype=torch.float32)
    angle = torch.zeros(4000, 2)
    x = model.features(sonar, angle, speed)["speed"].detach()
    y = 4.0 - sonar[:, 2] / 12.5  # 4 m/s at 0 m, 0 m/s at 50 m: against the law
    fit(model.nets["speed"], x, y, config=FitConfig(method="hybrid", epochs=8, batch_size=512, lr_c=0.01,
                                                    lr_sigma=0.01))
    return model.eval()


@pytest.fixture(scope="module", params=[(), ("speed",)], ids=["free", "cautious"])
def trained_speed(request):
    """The adversarial fit, flown free and with ``net.caution`` on the speed (the bound blends the network's V
    towards the rules' where they slow, which a closer echo only deepens: the law must survive it)."""
    return adversarial_speed(AUVNetConfig(caution=request.param))


def test_without_the_constraint_the_same_training_breaks_the_law():
    model = adversarial_speed(AUVNetConfig(monotone_speed=False))
    sonar = torch.tensor([[25.0, 25.0, 40.0, 25.0, 25.0], [25.0, 25.0, 5.0, 25.0, 25.0]])
    with torch.no_grad():
        v = model(sonar, torch.zeros(2, 2), torch.full((2, 1), 2.0))[:, 2]
    assert v[1] > v[0] + 0.5  # it learnt to speed up towards the obstacle
    assert model.nets["speed"].config.monotone is None


def test_the_adversarially_trained_speed_network_still_keeps_the_law(trained_speed):
    assert trained_speed.nets["speed"].monotone_violation() == 0.0


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(0.0, 50.0), min_size=5, max_size=5), st.integers(0, 4), st.floats(0.0, 1.0),
       st.floats(0.0, 4.0))
def test_a_closer_obstacle_on_any_sonar_never_raises_the_trained_speed(trained_speed, sonar, beam, closer, speed):
    near = list(sonar)
    near[beam] = sonar[beam] * closer
    with torch.no_grad():
        v = trained_speed(torch.tensor([sonar, near]), torch.zeros(2, 2), torch.tensor([[speed]] * 2))[:, 2]
    assert v[1] <= v[0] + 1e-4
    assert math.isfinite(float(v[0]))


@pytest.fixture(scope="module")
def expert_speed():
    return AUVController(parse_rule_bases(yaml.safe_load(EXPERT.read_text()), ("heading", "pitch", "speed"))).eval()


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(0.0, 50.0), min_size=5, max_size=5), st.integers(0, 4), st.floats(0.0, 1.0),
       st.floats(0.0, 4.0), st.floats(-180.0, 180.0), st.floats(-90.0, 90.0))
def test_a_closer_obstacle_on_any_sonar_never_raises_the_expert_speed(expert_speed, sonar, beam, closer, speed,
                                                                      t_h, t_v):
    """The expert rules, by finite differences on every sonar and any state, independently of
    ``monotone_violation()``."""
    near = list(sonar)
    near[beam] = sonar[beam] * closer
    with torch.no_grad():
        v = expert_speed(torch.tensor([sonar, near]), torch.tensor([[t_h, t_v]] * 2),
                         torch.tensor([[speed]] * 2))[:, 2]
    assert v[1] <= v[0] + 1e-4
