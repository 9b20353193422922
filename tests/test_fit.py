"""fit(): the three learning rules (eq. 10-12, Jang's hybrid), early stopping, restore, divergence, checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fnn_torch.models import FuzzyNeuralNetwork
from fnn_torch.training import FitConfig, FitResult, fit
from fnn_torch.training.fit import loss_fn


@pytest.fixture(scope="module")
def data():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(400, 2, generator=g) * 6 - 3  # (400, 2) on [-3, 3]^2
    y = torch.sin(x[:, 0]) * torch.cos(x[:, 1])  # (400,)
    return x, y


def net(order: int = 0) -> FuzzyNeuralNetwork:
    return FuzzyNeuralNetwork(n_mfs=(5, 5), ranges=((-3.0, 3.0), (-3.0, 3.0)), order=order)


def val_loss(model, x, y) -> float:
    with torch.no_grad():
        return float(loss_fn(model(x), y.reshape(len(y), -1)))


@pytest.mark.parametrize(
    ("cfg", "factor"),
    [
        (FitConfig(method="adam", lr_w=0.1, lr_c=0.03, lr_sigma=0.03, epochs=150), 0.02),
        (FitConfig(method="gd", lr_w=20.0, lr_c=1.0, lr_sigma=0.03, epochs=200, patience=None), 0.05),
        (FitConfig(method="gd", lr_w=20.0, lr_c=1.0, lr_sigma=0.03, epochs=60, batch_size=64, patience=None), 0.05),
        (FitConfig(method="hybrid", epochs=10), 0.05),
    ],
    ids=["adam", "gd", "gd-minibatch", "hybrid"],
)
def test_fit_lowers_validation_loss(data, cfg, factor):
    x, y = data
    model = net()
    result = fit(model, x, y, config=cfg)
    assert isinstance(result, FitResult)
    assert result.initial_val_loss == pytest.approx(0.5 * float(torch.mean(y**2)), rel=0.3)  # w = 0 at start
    assert result.best_val_loss < factor * result.initial_val_loss
    assert result.epochs_run == len(result.history) == cfg.epochs
    assert not result.stopped_early


@pytest.mark.parametrize("order", [0, 1])
def test_hybrid_is_fast(data, order):
    x, y = data
    result = fit(net(order), x, y, config=FitConfig(method="hybrid", epochs=3))
    assert result.best_val_loss < 0.05 * result.initial_val_loss
    # the first epoch's least-squares solve alone already beats many epochs of plain descent
    assert result.history[0]["val_loss"] < 0.1 * result.initial_val_loss


def test_learning_rates_act_separately(data):
    x, y = data
    model = net()
    with torch.no_grad():  # nonzero w so that dE/dc and dE/dsigma are nonzero from the first step
        model.w.copy_(torch.randn(model.w.shape, generator=torch.Generator().manual_seed(1)))
    c0, s0, w0 = model.c.detach().clone(), model.sigma.detach().clone(), model.w.detach().clone()
    fit(model, x, y, config=FitConfig(method="adam", lr_w=0.05, lr_c=1e-9, lr_sigma=1e-9, epochs=20, patience=None))
    assert (model.c - c0).abs().max() < 1e-6
    assert (model.sigma - s0).abs().max() < 1e-6
    assert (model.w - w0).abs().max() > 0.1

    model.load_state_dict({**model.state_dict(), "consequent.w": w0})
    c0, s0 = model.c.detach().clone(), model.sigma.detach().clone()
    fit(model, x, y, config=FitConfig(method="adam", lr_w=1e-9, lr_c=0.05, lr_sigma=0.05, epochs=20, patience=None))
    assert (model.w - w0).abs().max() < 1e-6
    assert (model.c - c0).abs().max() > 0.1
    assert (model.sigma - s0).abs().max() > 0.1


def test_early_stopping_restores_best_state():
    # Train towards 1 while validating against 0.5: validation improves while the output rises to 0.5,
    # then worsens, so patience must stop training and the epoch closest to 0.5 must be restored.
    x = torch.linspace(0, 1, 50)[:, None]
    model = FuzzyNeuralNetwork(n_mfs=(2,), ranges=((0.0, 1.0),))
    cfg = FitConfig(method="gd", lr_w=0.5, lr_c=1e-3, lr_sigma=1e-3, epochs=500, patience=5)
    result = fit(model, x, torch.ones(50), x, torch.full((50,), 0.5), config=cfg)
    assert result.stopped_early and result.stop_reason == "patience"
    assert 1 < result.best_epoch < result.epochs_run == result.best_epoch + cfg.patience < cfg.epochs
    losses = [r["val_loss"] for r in result.history]
    assert result.best_val_loss == min(losses) == losses[result.best_epoch - 1]
    assert losses[-1] > result.best_val_loss
    assert val_loss(model, x, torch.full((50,), 0.5)) == pytest.approx(result.best_val_loss, rel=1e-6)


def test_untrained_model_is_kept_when_nothing_improves():
    x = torch.linspace(0, 1, 40)[:, None]
    model = FuzzyNeuralNetwork(n_mfs=(3,), ranges=((0.0, 1.0),))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    result = fit(model, x, torch.ones(40), x, torch.zeros(40), config=FitConfig(patience=3, epochs=100))
    assert result.best_epoch == 0 and result.best_val_loss == result.initial_val_loss == 0.0
    assert result.epochs_run == 3 and result.stopped_early
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())


def test_callback_sees_every_epoch_and_can_stop(data):
    x, y = data
    seen = []
    result = fit(net(), x, y, config=FitConfig(epochs=50), callback=lambda r: seen.append(r) or r["epoch"] == 4)
    assert [r["epoch"] for r in seen] == [1, 2, 3, 4]
    assert {"epoch", "train_loss", "val_loss", "lr_w", "seconds"} <= set(seen[0])
    assert result.epochs_run == 4 and result.stopped_early and result.stop_reason == "callback"
    assert result.history == seen


def test_nan_target_raises_and_keeps_best_model(data):
    x, y = data
    y = y.clone()
    y[7] = float("nan")
    model = net()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    msg = r"diverged at epoch 1: training loss is nan; the best model \(epoch 0"
    with pytest.raises(FloatingPointError, match=msg):
        fit(model, x[:300], y[:300], x[300:], y[300:], config=FitConfig(method="adam"))
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())


@pytest.mark.parametrize(("absurd", "match"), [({"lr_w": 1e30}, "validation loss is inf"),
                                               ({"lr_c": 1e30}, "validation loss is nan")])
def test_absurd_learning_rate_raises_with_best_model_and_result(data, absurd, match):
    x, y = data
    model = net()
    # a sane first phase, then continue from that state with an absurd rate: w explodes to inf outputs,
    # c explodes until every rule's log firing is -inf and the softmax is 0/0
    first = fit(model, x, y, config=FitConfig(method="adam", lr_w=0.1, lr_c=0.03, lr_sigma=0.03, epochs=30))
    trained = {k: v.clone() for k, v in model.state_dict().items()}
    with pytest.raises(FloatingPointError, match=rf"diverged at epoch 1: {match}; the best model \(epoch 0") as info:
        fit(model, x, y, config=FitConfig(method="gd", epochs=50, **absurd))
    result = info.value.result
    assert isinstance(result, FitResult) and result.stop_reason == "diverged" and result.best_epoch == 0
    assert result.initial_val_loss == pytest.approx(first.best_val_loss, rel=1e-5)
    assert all(torch.equal(trained[k], v) for k, v in model.state_dict().items())


@pytest.mark.parametrize("name", ["lr_w", "lr_c", "lr_sigma"])
@pytest.mark.parametrize("value", [0.0, -0.1, float("nan"), float("inf")])
def test_nonpositive_learning_rate_is_rejected(name, value):
    with pytest.raises(ValueError, match=f"FitConfig.{name} must be a finite number > 0"):
        FitConfig(**{name: value})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"method": "sgd"}, "method must be one of"), ({"epochs": 0}, "epochs"), ({"batch_size": 0}, "batch_size"),
     ({"patience": 0}, "patience"), ({"val_fraction": 1.0}, "val_fraction"), ({"ridge": -1.0}, "ridge"),
     ({"ridge_to": "one"}, "ridge_to")],
)
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FitConfig(**kwargs)


def test_shape_validation(data):
    x, y = data
    with pytest.raises(ValueError, match=r"x must have shape \(N, 2\)"):
        fit(net(), x[:, :1], y)
    with pytest.raises(ValueError, match=r"x must have shape \(N, 2\)"):
        fit(net(), x[:, 0], y)
    with pytest.raises(ValueError, match="x has 400 rows but y has 399"):
        fit(net(), x, y[:-1])
    with pytest.raises(ValueError, match=r"y must have shape \(N,\) or \(N, 1\)"):
        fit(net(), x, torch.stack([y, y], 1))
    with pytest.raises(ValueError, match="validation x has 10 rows but validation y has 9"):
        fit(net(), x, y, x[:10], y[:9])
    with pytest.raises(ValueError, match="both x_val and y_val"):
        fit(net(), x, y, x_val=x)


def test_numpy_inputs_and_multiple_outputs(data):
    x, y = data
    model = FuzzyNeuralNetwork(n_mfs=(5, 5), ranges=((-3.0, 3.0), (-3.0, 3.0)), n_out=2)
    y2 = np.stack([y.numpy(), -2 * y.numpy()], axis=1)  # (N, 2)
    result = fit(model, x.numpy().astype(np.float64), y2, config=FitConfig(method="hybrid", epochs=3))
    assert result.best_val_loss < 0.05 * result.initial_val_loss


def test_deterministic_given_seed(data):
    x, y = data
    cfg = FitConfig(method="adam", epochs=8, batch_size=50, seed=3)

    def run(cfg):
        model = net()
        history = [{k: v for k, v in r.items() if k != "seconds"} for r in fit(model, x, y, config=cfg).history]
        return history, model.state_dict()

    (h1, s1), (h2, s2) = run(cfg), run(cfg)
    assert h1 == h2
    assert all(torch.equal(s1[k], s2[k]) for k in s1)
    h3, _ = run(FitConfig(method="adam", epochs=8, batch_size=50, seed=4))
    assert h3 != h1
    assert not math.isnan(h1[-1]["val_loss"])


def test_one_gd_step_is_minus_eta_times_the_gradient_for_each_group():
    """Eq. 10-12 as implemented: one full-batch ``gd`` epoch moves w by -eta_w dE/dw, c by -eta_c dE/dc and
    the width sigma itself by -eta_sigma dE/dsigma, each group with its own rate (against autograd at the
    start): eq. 12 exactly, not through the softplus behind which sigma is stored."""
    torch.manual_seed(0)
    x = torch.rand(200, 2, dtype=torch.float64) * 2 - 1  # float64: the steps are exact to 1e-12, not 1e-7
    y = torch.sin(2 * x[:, 0]) + x[:, 1] ** 2
    net = FuzzyNeuralNetwork(n_mfs=(3, 3), ranges=((-1, 1), (-1, 1))).double()
    with torch.no_grad():  # consequents away from 0, so that c and sigma have a gradient
        net.consequent.w.normal_()
    start = {k: v.detach().clone() for k, v in net.named_parameters()}
    sigma0 = net.membership.sigma.detach().clone()
    loss = loss_fn(net(x), y[:, None])
    dsigma_want = torch.autograd.grad(loss_fn(FuzzyNeuralNetwork.forward(net, x), y[:, None]),
                                      [net.membership.sigma_raw])[0] / torch.sigmoid(start["membership.sigma_raw"])
    grads = dict(zip((k for k, _ in net.named_parameters()),
                     torch.autograd.grad(loss, list(net.parameters())), strict=True))
    rates = {"consequent.w": 1e-3, "membership.c": 2e-3, "sigma": 3e-3}
    fit(net, x, y, x, y, config=FitConfig(method="gd", epochs=1, batch_size=None, lr_w=rates["consequent.w"],
                                          lr_c=rates["membership.c"], lr_sigma=rates["sigma"]))
    for name in ("consequent.w", "membership.c"):
        moved = dict(net.named_parameters())[name].detach() - start[name]
        assert torch.allclose(moved, -rates[name] * grads[name], rtol=1e-6, atol=1e-12), name
        assert moved.abs().max() > 0
    moved = net.membership.sigma.detach() - sigma0  # dE/dsigma = dE/d(raw) / sigmoid(raw)
    assert torch.allclose(moved, -rates["sigma"] * dsigma_want, rtol=1e-6, atol=1e-12)
    assert moved.abs().max() > 0


def test_gd_keeps_sigma_above_its_floor():
    """A step that would push a width through its floor stops just above it (eq. 12, projected)."""
    net = FuzzyNeuralNetwork(n_mfs=(2,), ranges=((-1, 1),)).double()
    x = torch.linspace(-1, 1, 50, dtype=torch.float64)[:, None]
    fit(net, x, torch.sign(x[:, 0]), x, torch.sign(x[:, 0]),
        config=FitConfig(method="gd", epochs=3, lr_sigma=1e6, patience=None))
    sigma, floor = net.membership.sigma.detach(), net.membership.sigma_floor
    assert torch.isfinite(sigma).all() and (sigma > floor).all()


def test_the_papers_online_form_runs():
    """``optim=gd optim.batch_size=1``: one update per sample (the paper's k), and it lowers the loss."""
    torch.manual_seed(1)
    x = torch.rand(60, 1, dtype=torch.float64) * 2 - 1
    y = x[:, 0] ** 2
    net = FuzzyNeuralNetwork(n_mfs=(3,), ranges=((-1, 1),)).double()
    r = fit(net, x, y, x, y, config=FitConfig(method="gd", epochs=5, batch_size=1, lr_w=0.2, lr_c=0.01,
                                              lr_sigma=0.01, patience=None))
    assert r.epochs_run == 5 and r.best_val_loss < 0.5 * r.initial_val_loss


@pytest.mark.parametrize("ridge", [0.0, 0.05], ids=["least-squares", "ridge"])
@pytest.mark.parametrize("order", [0, 1])
def test_the_hybrid_step_solves_the_least_squares_problem(ridge, order):
    """``solve_consequents`` sets w to argmin mean (A w - y)^2 + ridge |w|^2, against numpy: lstsq for
    ridge 0, and lstsq on the problem stacked with sqrt(ridge) I for ridge > 0 (the same minimiser)."""
    from fnn_torch.training.fit import solve_consequents

    torch.manual_seed(1)
    x = torch.rand(300, 2) * 2 - 1
    y = (torch.cos(3 * x[:, 0]) * x[:, 1])[:, None]
    net = FuzzyNeuralNetwork(n_mfs=(4, 3), ranges=((-1, 1), (-1, 1)), order=order)
    with torch.no_grad():
        solve_consequents(net, x, y, ridge)
        a = net.design_matrix(x).double().numpy()
    n, p = a.shape
    stacked = np.vstack([a / math.sqrt(n), math.sqrt(ridge) * np.eye(p)])
    target = np.vstack([y.double().numpy() / math.sqrt(n), np.zeros((p, 1))])
    want = np.linalg.lstsq(stacked, target, rcond=None)[0]
    got = net.w.detach().double().numpy().reshape(p, 1)
    fitted = 0.5 * np.mean((a @ got - y.numpy()) ** 2)
    best = 0.5 * np.mean((a @ want - y.numpy()) ** 2)
    assert fitted <= best * (1 + 1e-5) + 1e-9  # as good a fit (minimum-norm aside, when A is rank-deficient)
    if ridge > 0:  # a unique minimiser
        assert np.allclose(got, want, rtol=1e-4, atol=1e-5)


def test_the_ridge_towards_the_start_keeps_unfired_rules_and_solves_the_pulled_problem():
    """``solve_consequents(prior=w_0)`` is argmin mean (A w - y)^2 + ridge |w - w_0|^2 (numpy: lstsq on the
    problem stacked with sqrt(ridge) I against sqrt(ridge) w_0); a rule whose firing is 0 on every sample keeps
    w_0 exactly, where the ridge towards zero takes it to 0; ``fit(ridge_to="start")`` pulls towards the
    consequents it started from."""
    from fnn_torch.training.fit import solve_consequents

    torch.manual_seed(3)
    x = torch.rand(400, 2, dtype=torch.float64) * 0.8 - 1.0  # only the low end of each input: far rules unfired
    y = (torch.sin(3 * x[:, 0]) + x[:, 1])[:, None]
    # narrow MFs: the rules at +1 never fire on x < -0.2 (their normalised firing underflows to 0)
    net = FuzzyNeuralNetwork(n_mfs=(3, 3), ranges=((-1, 1), (-1, 1)), sigmas=((0.05,) * 3,) * 2,
                             sigma_floor_frac=0.005).double()
    with torch.no_grad():
        w0 = torch.linspace(-2.0, 2.0, net.w.numel(), dtype=torch.float64).reshape(net.w.shape)
        a = net.design_matrix(x).numpy()
        n, p = a.shape
        unfired = np.abs(a).max(axis=0) < 1e-300
        assert unfired.any() and not unfired.all()
        ridge = 0.01
        solve_consequents(net, x, y, ridge, prior=w0)
        pulled = net.w.detach().numpy().reshape(p, 1).copy()
        solve_consequents(net, x, y, ridge)
        zeroed = net.w.detach().numpy().reshape(p, 1).copy()
    stacked = np.vstack([a / math.sqrt(n), math.sqrt(ridge) * np.eye(p)])
    target = np.vstack([y.numpy() / math.sqrt(n), math.sqrt(ridge) * w0.numpy().reshape(p, 1)])
    assert np.allclose(pulled, np.linalg.lstsq(stacked, target, rcond=None)[0], rtol=1e-6, atol=1e-9)
    assert np.array_equal(pulled[unfired], w0.numpy().reshape(p, 1)[unfired])
    assert np.all(zeroed[unfired] == 0.0)
    with torch.no_grad():  # ridge 0: the least-squares solution nearest w_0, which leaves unfired rules at w_0
        solve_consequents(net, x, y, 0.0, prior=w0)
        nearest = net.w.detach().numpy().reshape(p, 1).copy()
    assert np.allclose(nearest[unfired], w0.numpy().reshape(p, 1)[unfired])
    with torch.no_grad():
        net.w.copy_(w0)
    r = fit(net, x, y, x, y, config=FitConfig(method="hybrid", epochs=2, ridge=ridge, ridge_to="start", lr_c=1e-9,
                                              lr_sigma=1e-9, patience=None))
    assert r.best_epoch >= 1  # a trained state was kept, not the start
    kept = net.w.detach().numpy().reshape(p, 1)
    assert np.allclose(kept[unfired], w0.numpy().reshape(p, 1)[unfired])


def _gd_problem():
    torch.manual_seed(2)
    x = torch.rand(150, 2, dtype=torch.float64) * 2 - 1
    y = torch.sin(2 * x[:, 0]) * x[:, 1]
    model = FuzzyNeuralNetwork(n_mfs=(3, 3), ranges=((-1, 1), (-1, 1))).double()
    with torch.no_grad():
        model.consequent.w.normal_()
    return model, x, y


def test_weight_decay_acts_on_w_only():
    """One gd epoch with weight_decay lambda: w moves by -eta_w (dE/dw + lambda w); c and the widths move as
    without it (the decay is on w only)."""
    plain, x, y = _gd_problem()
    decayed, _, _ = _gd_problem()
    w0, c0 = plain.consequent.w.detach().clone(), plain.membership.c.detach().clone()
    (grad_w,) = torch.autograd.grad(loss_fn(plain(x), y[:, None]), [plain.consequent.w])
    cfg = FitConfig(method="gd", epochs=1, batch_size=None, lr_w=1e-3, lr_c=1e-3, lr_sigma=1e-3)
    fit(plain, x, y, x, y, config=cfg)
    fit(decayed, x, y, x, y, config=FitConfig(**{**cfg.__dict__, "weight_decay": 0.5}))
    assert torch.allclose(decayed.consequent.w - w0, -1e-3 * (grad_w + 0.5 * w0), rtol=1e-6, atol=1e-12)
    assert torch.allclose(decayed.membership.c, plain.membership.c, rtol=0, atol=1e-12)
    assert not torch.equal(decayed.membership.c, c0)


def test_an_improvement_below_min_delta_does_not_count():
    """One small gd step lowers the validation loss by less than min_delta: the untrained state is kept."""
    model, x, y = _gd_problem()
    start = {k: v.detach().clone() for k, v in model.state_dict().items()}
    r = fit(model, x, y, x, y, config=FitConfig(method="gd", epochs=1, batch_size=None, lr_w=1e-4, lr_c=1e-4,
                                                 lr_sigma=1e-4, min_delta=1.0))
    assert r.best_epoch == 0 and r.best_val_loss == r.initial_val_loss
    assert all(torch.equal(v, start[k]) for k, v in model.state_dict().items())
    moved = fit(model, x, y, x, y, config=FitConfig(method="gd", epochs=1, batch_size=None, lr_w=1e-4,
                                                     lr_c=1e-4, lr_sigma=1e-4))
    assert moved.best_epoch == 1 and moved.best_val_loss < moved.initial_val_loss  # the same step counts at 0


def test_a_split_that_leaves_no_training_or_no_validation_sample_is_refused():
    x = torch.rand(3, 2)
    with pytest.raises(ValueError, match=r"fit: 3 samples cannot be split with val_fraction=0.1; pass x_val"):
        fit(net(), x, x[:, 0], config=FitConfig(val_fraction=0.1))


@pytest.mark.parametrize("ridge_to", ["start", "zero"])
def test_imitation_keeps_the_experts_turn_where_the_samples_never_reach(ridge_to):
    """The expert heading network refit (hybrid, the default rates and ridge) on open-water samples with the goal
    within 10 deg of the nose, labelled with the expert's command plus 1 deg: with ``ridge_to="start"`` it turns
    as hard as the expert (9.7 deg) when the goal is 90 deg off, which no sample shows; the ridge towards zero
    leaves the rules of that bearing at 0, so the network barely turns towards a goal abeam (0.1 deg here)."""
    from pathlib import Path

    import yaml

    from fnn_torch.models.auv import AUVController
    from fnn_torch.rules import parse_rule_bases

    expert = Path(__file__).resolve().parents[1] / "configs" / "rule_base" / "expert.yaml"
    model = AUVController(parse_rule_bases(yaml.safe_load(expert.read_text()), ("heading", "pitch", "speed")))
    net = model.nets["heading"]
    gen = torch.Generator().manual_seed(0)
    n = 4000
    sonar = torch.full((n, 5), model.sonar.range_m)
    bearing = torch.rand(n, generator=gen) * 20.0 - 10.0
    target = torch.stack([bearing, torch.zeros(n)], dim=1)
    speed = torch.rand(n, 1, generator=gen) * model.vehicle.max_speed_mps
    x = model.features(sonar, target, speed)["heading"]
    with torch.no_grad():
        y = net(x) + 1.0
    abeam = model.features(torch.full((2, 5), 50.0), torch.tensor([[90.0, 0.0], [-90.0, 0.0]]),
                           torch.full((2, 1), 2.0))["heading"]
    with torch.no_grad():
        before = net(abeam)[:, 0]
    r = fit(net, x, y, config=FitConfig(method="hybrid", epochs=3, lr_c=0.002, lr_sigma=0.002, batch_size=1024,
                                        patience=None, ridge=1e-3, ridge_to=ridge_to))
    assert r.best_epoch >= 1
    with torch.no_grad():
        after = net(abeam)[:, 0]
    assert torch.allclose(before, torch.tensor([9.7, -9.7]), atol=0.1)
    if ridge_to == "start":
        assert torch.allclose(after, before, atol=0.5)
    else:
        assert (after.abs() < 1.0).all()
