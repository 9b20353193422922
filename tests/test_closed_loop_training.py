"""Closed-loop training: the objective's laws on real flights, the parameter vector, an improving tiny run,
resume after an interruption, and the monotone speed law after training."""

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from fnn_torch.export.graph import CompactController
from fnn_torch.export.reference import NumpyGraph
from fnn_torch.models.auv import AUVController, AUVNetConfig
from fnn_torch.sim.controllers import StraightToGoal
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import open_water, paper
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.training.checkpoint import build_model, model_spec
from fnn_torch.training.closed_loop import (
    ClosedLoopConfig,
    Objective,
    ParameterVector,
    flight_scores,
    fly,
    train_closed_loop,
    training_flights,
)
from fnn_torch.training.closed_loop import state as saved_state
from fnn_torch.training.closed_loop.stage import search_vector

RULES = yaml.safe_load((Path(__file__).parents[1] / "configs/rule_base/expert.yaml").read_text())
V, S = VehicleParams(), SonarConfig()
TINY = ClosedLoopConfig(generations=3, popsize=6, worlds_per_kind=1, clutter_per_generation=1,
                        passages_per_generation=0, climbs_per_generation=0, val_every=1, episode_time_s=140.0,
                        val_every_family=False)  # validation: the typical kinds and clutter (210 flights)


def expert() -> AUVController:
    return build_model(model_spec(V, S, AUVNetConfig(), RULES))


class Cruise:
    """Pure pursuit at a fixed speed (no avoidance)."""

    def __init__(self, speed):
        self.speed = speed

    def __call__(self, sonar, target_angle, speed):
        straight = StraightToGoal(V, S)(sonar, target_angle, speed)
        straight[:, 2] = self.speed
        return straight


# ---- the objective -----------------------------------------------------------------------------------------

def test_a_collision_scores_below_any_flight_without_one():
    o = Objective()
    hit = run_episodes([paper("horizontal")], StraightToGoal(V, S), V, S, path_ratio=False)
    still = run_episodes([paper("horizontal")], Cruise(0.0), V, S, max_time_s=200.0, path_ratio=False)
    assert hit.metrics["collided"][0] and still.metrics["timeout"][0]
    j_hit, j_still = flight_scores(hit, o, V)[0], flight_scores(still, o, V)[0]
    # the worst a flight without a collision can score is minus the sum of the other weights
    assert j_hit <= -o.collision < -(o.goal + o.time + o.clearance + o.effort + o.progress) <= j_still


def test_a_faster_safe_flight_scores_higher():
    o = Objective()
    fast = run_episodes([open_water("horizontal")], Cruise(4.0), V, S, path_ratio=False)
    slow = run_episodes([open_water("horizontal")], Cruise(3.0), V, S, path_ratio=False)
    assert fast.metrics["reached"][0] and slow.metrics["reached"][0]
    assert flight_scores(fast, o, V)[0] > flight_scores(slow, o, V)[0]


def test_objective_refuses_a_collision_weight_that_a_safe_flight_could_outweigh():
    with pytest.raises(ValueError, match=r"collision .* must exceed the sum"):
        Objective(collision=2.0)
    with pytest.raises(ValueError, match="margin_m must be a finite number > 0"):
        Objective(margin_m=0.0)


# ---- the parameter vector and the population graph ---------------------------------------------------------

def test_zero_vector_is_the_start_and_a_vector_round_trips_through_the_model():
    model = expert()
    pv = ParameterVector(model, TINY)
    assert pv.n == 2 * 47 + 189 + 189 + 243
    rng = np.random.default_rng(0)
    theta = 0.3 * rng.standard_normal(pv.n)
    other = expert()
    pv.load_into(other, theta)
    back = pv.encode(other)
    c, sigma, w = pv.decode(theta)
    c2, sigma2, w2 = pv.decode(back)
    assert np.allclose(c, c2, atol=1e-5) and np.allclose(sigma, sigma2, rtol=1e-5)
    assert all(np.allclose(a, b, atol=1e-4) for a, b in zip(w, w2, strict=True))
    assert np.allclose(pv.encode(expert()), 0.0, atol=1e-5)


def test_a_population_flies_each_member_as_its_own_graph():
    model = expert()
    pv = ParameterVector(model, TINY)
    thetas = np.random.default_rng(1).standard_normal((3, pv.n))
    rng = np.random.default_rng(2)
    sonar, target = rng.uniform(0, 50, (6, 5)), rng.uniform(-180, 180, (6, 2))
    speed = rng.uniform(0, 4, (6, 1))
    together = pv.controller(thetas, [0, 1, 2, 0, 1, 2])(sonar, target, speed)
    for k in range(3):
        other = expert()
        pv.load_into(other, thetas[k])
        alone = NumpyGraph(CompactController(other))(sonar, target, speed)
        with torch.no_grad():
            torch_out = other(*(torch.tensor(a, dtype=torch.float32) for a in (sonar, target, speed))).numpy()
        assert np.abs(together[k::3] - alone[k::3]).max() < 1e-4
        assert np.abs(together[k::3] - torch_out[k::3]).max() < 2e-3


def test_the_pursuit_term_measures_the_open_water_deviation_from_the_start():
    """Zero for the start; for a vector that moves one open-water rule's consequent (every sonar D, the
    goal dead ahead) by 3 deg, that 3 deg in units of the 10 deg limit; and the candidate score loses
    ``pursuit`` times it."""
    from fnn_torch.training.closed_loop.stage import _anchored

    model = expert()
    pv = ParameterVector(model, TINY)
    pv.open_water(S.range_m, V.max_speed_mps)
    assert pv.open_water_deviation(np.zeros((1, pv.n))) == pytest.approx([0.0], abs=1e-12)
    # the pitch rule (S3, S4, S5 all D, T_V ZO): its consequent w moves by 3 deg
    net = model.nets["pitch"]
    table = net.rule_table.numpy()  # (R, n_in) MF index of each input
    d, zo = net.config.n_mfs[0] - 1, net.config.n_mfs[3] // 2
    rule = int(np.flatnonzero((table[:, :3] == d).all(axis=1) & (table[:, 3] == zo))[0])
    theta = np.zeros(pv.n)
    first_w_pitch = 2 * len(pv.units) + len(pv.w0[0])
    theta[first_w_pitch + rule] = 3.0 / TINY.scale_w_deg
    dev = float(pv.open_water_deviation(theta[None])[0])
    # the command moves by 3 deg times that rule's share of the firing, largest on the grid at T_V = 0:
    # the product over inputs of its MF's share (u = 2 for D; the full-grid rule base separates)
    c, sigma = net.c.detach().numpy().astype(float), net.sigma.detach().numpy().astype(float)
    share = 1.0
    for i, (x, j) in enumerate(((2.0, d), (2.0, d), (2.0, d), (0.0, zo))):
        mu = np.exp(-(((x - c[i]) / sigma[i]) ** 2))[: net.config.n_mfs[i]]
        share *= mu[j] / mu.sum()
    assert dev == pytest.approx(0.3 * share, rel=1e-6)
    scores = np.zeros((2, 4))
    cfg = dataclasses.replace(TINY, pursuit=2.0, anchor=0.0)
    got = _anchored(cfg, np.vstack([np.zeros(pv.n), theta]), scores, pv)
    assert got == pytest.approx([0.0, -2.0 * dev])


def test_flies_better_wins_only_beyond_the_noise_of_the_draws():
    """By hand: a gain G on k of n flights has mean k G / n and standard error about sqrt(k) G / n, so it is
    sqrt(k) standard errors. On one flight (a collision the other controller had on that draw) it is one, and
    does not win at z = 2; on ten flights (3.2) it does; so does a gain on every flight; a tie or a loss never."""
    from fnn_torch.training.closed_loop import flies_better

    base = np.random.default_rng(0).normal(0.0, 1.0, 200)
    both = {"flight_scores": tuple(base)}

    def gained(k):
        d = base.copy()
        d[:k] += 10.0
        return {"flight_scores": tuple(d)}

    assert not flies_better(gained(1), both, z=2.0)
    assert flies_better(gained(1), both, z=0.5)
    assert flies_better(gained(10), both, z=2.0) and not flies_better(gained(10), both, z=3.5)
    assert flies_better({"flight_scores": tuple(base + 0.05)}, both, z=2.0)
    assert not flies_better(both, both, z=0.0) and not flies_better(both, gained(10), z=0.0)


def test_flies_better_refuses_summaries_of_other_flights_or_non_finite_scores():
    from fnn_torch.training.closed_loop import flies_better

    three, two = {"flight_scores": (0.0, 1.0, 2.0)}, {"flight_scores": (0.0, 1.0)}
    with pytest.raises(ValueError, match="same flights"):
        flies_better(three, two)
    with pytest.raises(ValueError, match="same flights"):
        flies_better({"flight_scores": (1.0,)}, {"flight_scores": (0.0,)})
    with pytest.raises(ValueError, match="not finite"):
        flies_better({"flight_scores": (0.0, float("nan"), 2.0)}, three)
    assert not flies_better({"flight_scores": (1e-12, 1e-12, 1e-12)}, {"flight_scores": (0.0, 0.0, 0.0)})


def test_the_stage_holds_the_pursuit_to_its_reference(monkeypatch, tmp_path):
    """``train_closed_loop(reference=...)`` hands its reference (the pipeline passes the expert rules) to the
    open-water grid, not the model being trained."""
    seen = []
    original = ParameterVector.open_water

    def spy(self, range_m, max_speed_mps, reference=None):
        seen.append(reference)
        return original(self, range_m, max_speed_mps, reference)

    monkeypatch.setattr(ParameterVector, "open_water", spy)
    rules = expert()
    cfg = dataclasses.replace(TINY, generations=1, pursuit=2.0, val_worlds_per_kind=0, val_draws=1)
    from fnn_torch.sim.scenarios import validation_set

    train_closed_loop(expert(), cfg, V, S, 2, validation_set(clutter_seeds=0)[:2], tmp_path, log=lambda *_: None,
                      reference=rules)
    assert len(seen) == 1 and seen[0] is rules


def test_the_pursuit_term_holds_to_a_reference_other_than_the_start():
    """From a start whose open-water pitch rule moved 3 deg away from the expert rules, measured against the
    expert: the start's own deviation is that move's (as ``dev`` above, by symmetry), and the vector that
    moves the rule back to the expert's consequent deviates by zero."""
    start, rules = expert(), expert()
    net = start.nets["pitch"]
    table = net.rule_table.numpy()
    d, zo = net.config.n_mfs[0] - 1, net.config.n_mfs[3] // 2
    rule = int(np.flatnonzero((table[:, :3] == d).all(axis=1) & (table[:, 3] == zo))[0])
    with torch.no_grad():
        net.w[rule, 0] += 3.0
    own, held = ParameterVector(start, TINY), ParameterVector(start, TINY)
    own.open_water(S.range_m, V.max_speed_mps)
    held.open_water(S.range_m, V.max_speed_mps, reference=rules)
    back = np.zeros(held.n)
    back[2 * len(held.units) + len(held.w0[0]) + rule] = -3.0 / TINY.scale_w_deg
    assert own.open_water_deviation(np.zeros((1, own.n))) == pytest.approx([0.0], abs=1e-12)
    moved = float(held.open_water_deviation(np.zeros((1, held.n)))[0])
    assert 0.0 < moved <= 0.3 + 1e-6
    assert own.open_water_deviation(back[None]) == pytest.approx([moved], rel=1e-5)
    assert held.open_water_deviation(back[None]) == pytest.approx([0.0], abs=1e-5)


def test_training_worlds_are_fresh_per_generation_and_seeded():
    a, lag_a = training_flights(TINY, 0)
    b, _ = training_flights(TINY, 1)
    again, lag_again = training_flights(TINY, 0)
    assert [s.start for s in a] == [s.start for s in again] and (lag_a == lag_again).all()
    assert [s.start for s in a] != [s.start for s in b]
    kinds = {s.name.split("_")[0] for s in a}
    assert len(kinds) == 9 and "clutter" in kinds  # every kind of typical world, and clutter fields
    assert all(int(s.name.split("_")[1]) >= 1_000_000 for s in a if s.name.startswith("clutter"))  # not the suite's


def _added_worlds(count_field: str, n: int, label: str) -> list:
    """The ``n`` worlds that ``count_field`` adds to generation 0's training flights, after the laws the kinds
    share: the other worlds stay as they were, the added ones are named ``<label> k`` in order, the same
    again for the same generation and other ones for the next."""
    cfg = dataclasses.replace(TINY, **{count_field: n})
    with_added, _ = training_flights(cfg, 0)
    without, _ = training_flights(TINY, 0)
    assert with_added[: len(without)] == without
    added = with_added[len(without):]
    assert [s.name.split(":")[0] for s in added] == [f"{label} {k}" for k in range(n)]
    assert [s.env for s in added] == [s.env for s in training_flights(cfg, 0)[0][len(without):]]
    assert [s.env for s in added] != [s.env for s in training_flights(cfg, 1)[0][len(without):]]
    return added


def test_passages_are_seeded_in_their_own_stream_and_never_the_suites():
    """Corridors and walls with a gap join the training worlds without changing the others, reproducibly,
    with exits inside the stated ranges and never the geometry of the suite's or the validation set's."""
    from fnn_torch.sim.scenarios import suite, validation_set

    passages = _added_worlds("passages_per_generation", 4, "passage")
    assert ["corridor" in s.name for s in passages] == [True, False, True, False]
    for s in passages:
        centre, width = map(float, re.search(r"([+-]\d+) m, (\d+) m wide$", s.name).groups())
        assert abs(centre) <= 35.5 and 23.5 <= width <= 40.5
    known = {s.env for s in suite() + validation_set()}
    assert not known & {s.env for s in passages}


def test_any_registered_family_joins_training_and_validation_and_a_held_out_one_leaves_both():
    """``families`` adds fresh worlds of a registry family to every generation (the others stay as they were) and
    ``val_worlds_per_kind`` of them to validation; ``hold_out`` removes a family from both, given ones included
    (the validation set's passages, its clutter fields)."""
    from fnn_torch.sim.scenarios import validation_set
    from fnn_torch.training.closed_loop import validation_flights

    cfg = dataclasses.replace(TINY, families={"overhang": 2}, val_worlds_per_kind=1, val_draws=1)
    added = _added_worlds_of(cfg, 2, "overhang")
    assert all(s.family == "overhang" and s.plane == "vertical" for s in added)
    val, _ = validation_flights(validation_set(), cfg)
    assert [s.family for s in val].count("overhang") == 1 and "passage" in {s.family for s in val}
    held = dataclasses.replace(cfg, hold_out=("overhang", "passage", "clutter", "wall"))
    for flights in (training_flights(held, 0)[0], training_flights(held, 4)[0], validation_flights(validation_set(),
                                                                                                   held)[0]):
        assert flights and not {s.family for s in flights} & {"overhang", "passage", "clutter", "wall"}
    assert {s.family for s in validation_flights(validation_set(), held)[0]} >= {"ahead", "climb", "seabed"}


def _added_worlds_of(cfg, n: int, label: str) -> list:
    with_added, _ = training_flights(cfg, 0)
    without, _ = training_flights(dataclasses.replace(cfg, families={}), 0)
    assert with_added[: len(without)] == without
    added = with_added[len(without):]
    assert [s.name.split(":")[0] for s in added] == [f"{label} {k}" for k in range(n)]
    assert [s.env for s in added] != [s.env for s in training_flights(cfg, 1)[0][len(without):]]
    return added


def test_common_random_numbers_give_equal_members_equal_scores():
    pv = ParameterVector(expert(), TINY)
    scenarios, lagged = training_flights(dataclasses.replace(TINY, faults=dataclasses.replace(TINY.faults, prob=1.0)),
                                         0)
    scores, _ = fly(pv, np.zeros((3, pv.n)), scenarios, V, S, 2, Objective(), seed=0, lagged=lagged)
    assert np.array_equal(scores[0], scores[1]) and np.array_equal(scores[0], scores[2])


# ---- the stage ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("closed_loop")
    model = expert()
    from fnn_torch.sim.scenarios import validation_set

    validation = validation_set(clutter_seeds=1)
    result = train_closed_loop(model, TINY, V, S, 2, validation, out, log=lambda *_: None)
    return model, result, out, validation


def test_a_tiny_run_improves_its_training_objective_from_the_expert(tmp_path):
    """Two generations of 8 candidates: the estimate beats the expert on the worlds it was trained on.

    Flown again on both generations' worlds with the same fault draws, the gain was positive for each of
    the seeds 0-4 (0.001 to 0.68) with a clearance term of 1 x the shortfall below 5 m and no pursuit term;
    seed 0 gives 0.09.
    With the default's 2 x below 8 m, two generations are within the noise (-0.48 to +0.41 over seeds 0-4),
    so this test pins the search's mechanism on the gentler objective, over the unpinned vector it was
    measured on (``exact_open_water=False``, no mirror ties; pinned, seed 0 loses 0.04 in two generations); the
    default's gain
    is measured on validation (``closed_loop.csv``, README).
    """
    cfg = ClosedLoopConfig(generations=2, popsize=8, worlds_per_kind=1, clutter_per_generation=1,
                           passages_per_generation=0, climbs_per_generation=0, replay_per_generation=0, val_every=2,
                           episode_time_s=140.0, objective=Objective(clearance=1.0, margin_m=5.0), pursuit=0.0,
                           exact_open_water=False, mirror=False, mirror_vertical=False)
    model = expert()
    pv = ParameterVector(model, cfg)
    from fnn_torch.sim.scenarios import validation_set

    result = train_closed_loop(model, cfg, V, S, 2, validation_set(clutter_seeds=1), tmp_path, log=lambda *_: None)
    theta = saved_state.load(tmp_path)["search"]["theta"]
    (a, lag_a), (b, lag_b) = training_flights(cfg, 0), training_flights(cfg, 1)
    scores, _ = fly(pv, np.stack([np.zeros(pv.n), theta]), a + b, V, S, 2, cfg.objective, seed=0,
                    lagged=np.concatenate([lag_a, lag_b]))
    assert scores[1].mean() - scores[0].mean() > 0.05
    assert result["vehicle_steps"] == sum(r["vehicle_steps"] for r in result["history"])


def test_every_validated_estimate_scores_what_it_scores_as_shipped(tiny_run):
    """Validation flies an estimate as it ships (the float32 model holding it, from its own parameters): each
    validated estimate's logged score and collisions are exactly those of ``validation_score`` of the model
    that holds it, to the last bit, and so are the kept one's of the returned model."""
    from fnn_torch.training.closed_loop.flights import validation_score

    model, result, out, validation = tiny_run
    start = search_vector(expert(), TINY)  # as the stage pins and ties its vector (the reference is the start)
    rows = {r["generation"]: r for r in result["validation"] if not r["averaged"]}
    estimates = [(g, theta) for g, theta, _ in saved_state.load(out)["validated"] if g > 0]
    assert len(estimates) == TINY.generations
    for g, theta in estimates:
        flown = validation_score(start.model_with(expert(), theta), validation, V, S, 2, TINY)
        assert (flown["score"], flown["collisions"]) == (rows[g]["val_score"], rows[g]["val_collisions"]), g
    kept = rows[result["chosen_generation"]]
    flown = validation_score(model, validation, V, S, 2, TINY)
    assert (flown["score"], flown["collisions"]) == (kept["val_score"], kept["val_collisions"])


def test_models_flown_side_by_side_score_what_each_scores_alone(tiny_run):
    """``validation_scores`` flies several models as the members of one batch: each one's score and counts
    are exactly its ``validation_score``, whatever flies beside it."""
    from fnn_torch.training.closed_loop.flights import validation_score, validation_scores

    _, _, _, validation = tiny_run
    start = ParameterVector(expert(), TINY)
    other = start.model_with(expert(), np.random.default_rng(3).normal(0.0, 1.0, start.n))
    alone = [validation_score(m, validation, V, S, 2, TINY) for m in (other, expert())]
    assert alone[0]["score"] != alone[1]["score"]  # two different controllers
    assert validation_scores([other, expert()], validation, V, S, 2, TINY) == alone
    assert validation_scores([expert(), other], validation, V, S, 2, TINY) == alone[::-1]
    assert validation_scores([], validation, V, S, 2, TINY) == []


def test_a_mirrored_model_shares_a_batch_only_with_models_of_its_own_structure():
    """``side_by_side`` puts the starts of several vectors in one numpy graph; a graph with mirror blocks (its
    images, its fixed tie-break networks) and one without differ in more than their parameters, so they are
    not flown as members of one batch, while two mirrored models are, each flying as it flies alone."""
    from fnn_torch.training.closed_loop.flights import side_by_side

    mirrored = build_model(model_spec(V, S, AUVNetConfig(mirror=("horizontal", "vertical")), RULES))
    plain = ParameterVector(expert(), TINY)
    one = ParameterVector(mirrored, TINY)
    assert side_by_side([plain, one]) is None and side_by_side([one, plain]) is None
    other = ParameterVector(one.model_with(mirrored, np.random.default_rng(4).normal(0.0, 1.0, one.n)), TINY)
    rng = np.random.default_rng(5)
    sonar, target = rng.uniform(0.0, 55.0, (50, 5)), rng.uniform(-180.0, 180.0, (50, 2))
    speed, alt = rng.uniform(0.0, 4.0, (50, 1)), np.full((50, 1), 100.0)
    alone = [pv.controller(np.zeros((1, pv.n)))(sonar, target, speed, alt) for pv in (one, other)]
    graph = side_by_side([one, other])
    graph.member = np.repeat([0, 1], 50)
    together = graph(np.tile(sonar, (2, 1)), np.tile(target, (2, 1)), np.tile(speed, (2, 1)), np.tile(alt, (2, 1)))
    assert np.abs(alone[0] - alone[1]).max() > 1.0  # two different controllers
    assert np.abs(together - np.concatenate(alone)).max() < 1e-9


def test_the_trained_speed_network_is_still_monotone(tiny_run):
    model, _, _, _ = tiny_run
    speed = model.nets["speed"]
    assert speed.monotone_violation() == 0.0
    # independently: a closer obstacle on any one sonar never raises V, by finite differences on random states
    rng = np.random.default_rng(3)
    sonar = rng.uniform(0, 50, (400, 5)).astype(np.float32)
    target = rng.uniform(-180, 180, (400, 2)).astype(np.float32)
    v = rng.uniform(0, 4, (400, 1)).astype(np.float32)
    with torch.no_grad():
        base = model(*(torch.from_numpy(a) for a in (sonar, target, v)))[:, 2].numpy()
        for k in range(5):
            closer = sonar.copy()
            closer[:, k] *= 0.7
            lower = model(torch.from_numpy(closer), torch.from_numpy(target), torch.from_numpy(v))[:, 2].numpy()
            assert (lower <= base + 1e-4).all(), k


def test_the_stage_resumes_from_its_state_to_the_same_result(tiny_run, tmp_path):
    model, result, _, validation = tiny_run
    # stop after generation 1: keep the state as it was then, by re-running a one-generation stage
    short = dataclasses.replace(TINY, generations=1)
    first = expert()
    train_closed_loop(first, short, V, S, 2, validation, tmp_path, log=lambda *_: None)
    state = saved_state.load(tmp_path)
    assert state["generation"] == 1
    resumed = expert()
    logs = []
    again = train_closed_loop(resumed, TINY, V, S, 2, validation, tmp_path, log=logs.append)
    assert any("resuming after generation 1" in line for line in logs)
    def untimed(rows):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]

    assert untimed(again["history"]) == untimed(result["history"]) and again["validation"] == result["validation"]
    for (name, a), b in zip(model.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


def _untimed(rows):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


def test_validation_flown_in_a_background_process_gives_the_same_stage(tiny_run, tmp_path):
    from fnn_torch.background import Background

    model, result, _, validation = tiny_run
    flown = expert()
    with Background() as background:
        again = train_closed_loop(flown, TINY, V, S, 2, validation, tmp_path, log=lambda *_: None,
                                  background=background)
    assert _untimed(again["history"]) == _untimed(result["history"]) and again["validation"] == result["validation"]
    for (name, a), b in zip(model.state_dict().items(), flown.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


class _Stopped(Exception):
    pass


class _NeverFlies:
    """A background that takes every validation and stops the run when one is waited for."""

    enabled = True

    def submit(self, fn, *args):
        class Pending:
            def done(self):
                return False

            def result(self):
                raise _Stopped

        return Pending()


def test_a_stage_stopped_with_validations_pending_flies_them_on_resume(tiny_run, tmp_path):
    model, result, _, validation = tiny_run
    with pytest.raises(_Stopped):
        train_closed_loop(expert(), TINY, V, S, 2, validation, tmp_path, log=lambda *_: None, background=_NeverFlies())
    state = saved_state.load(tmp_path)
    assert state["generation"] == TINY.generations and not state["validation"]
    assert [g for g, _, _ in state["pending"]] == list(range(TINY.generations + 1))  # val_every=1: all waiting
    resumed = expert()
    again = train_closed_loop(resumed, TINY, V, S, 2, validation, tmp_path, log=lambda *_: None)
    assert again["validation"] == result["validation"] and not saved_state.load(tmp_path)["pending"]
    for (name, a), b in zip(model.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


def test_the_mean_of_the_last_safe_estimates_is_one_more_candidate(tmp_path):
    """``average_last=2``: after the last generation the mean of the last two safe validated estimates is flown
    on the validation flights as it would ship (its score is exactly that flight's), and selection keeps the best
    safe row."""
    from fnn_torch.sim.scenarios import validation_set
    from fnn_torch.training.closed_loop.flights import training_sonar, validation_flights

    # four validations, at least two of them safe (the mechanism, on the unpinned, untied vector; a search seed
    # whose tiny run gives them: the averaging is under test here, not the search)
    cfg = dataclasses.replace(TINY, average_last=2, generations=4, exact_open_water=False, mirror=False,
                              mirror_vertical=False, seed=2)
    validation = validation_set(clutter_seeds=1)
    model = expert()
    pv = ParameterVector(model, cfg)
    result = train_closed_loop(model, cfg, V, S, 2, validation, tmp_path, log=lambda *_: None)
    state = saved_state.load(tmp_path)
    rows = result["validation"]
    safe = [(g, theta) for g, theta, ok in state["validated"] if g > 0 and ok]
    assert len(safe) >= 2 and rows[-1]["averaged"] and rows[-1]["generation"] == cfg.generations
    assert not any(r["averaged"] for r in rows[:-1])
    mean = np.mean([theta for _, theta in safe[-2:]], axis=0)
    flights, lagged = validation_flights(validation, cfg)
    shipped = pv.shipped(model, mean)
    scores, _ = fly(shipped, np.zeros(shipped.n), flights, V, training_sonar(S, cfg.faults), 2, cfg.objective,
                    seed=cfg.seed, lagged=lagged)
    assert rows[-1]["val_score"] == pytest.approx(float(scores.mean()), abs=1e-12)
    kept = max((r for r in rows if r["val_collisions"] <= r["val_collisions_start"]), key=lambda r: r["val_score"])
    assert (result["chosen_generation"], result["chosen_averaged"]) == (kept["generation"], kept["averaged"])


# ---- explain ------------------------------------------------------------------------------------------------

def test_explain_names_the_moved_mfs_and_changed_rules_linguistically(tmp_path):
    from fnn_torch.explain import explain, main
    from fnn_torch.training.checkpoint import save_checkpoint

    spec = model_spec(V, S, AUVNetConfig(), RULES)
    model = build_model(spec)
    save_checkpoint(tmp_path / "expert.pt", model, spec)
    heading = model.nets["heading"]
    with torch.no_grad():  # move one MF and one rule by hand: S3 is O narrower, the first rule to -10 (TRR)
        heading.membership.c[2, 1] += 0.2
        heading.w[0, 0] = -10.0
    save_checkpoint(tmp_path / "model.pt", model, spec)
    text = explain(tmp_path, top=1)
    assert "heading network: membership functions that moved most\n  S3 is O: centre u 1.300 -> 1.500" in text
    first = " and ".join(f"{i} is {rb[t]}" for i, rb, t in zip(("S1", "S2", "S3", "T_H"),
                                                                  model.rule_bases["heading"].labels,
                                                                  heading.rule_table[0].tolist(), strict=True))
    assert f"{first} -> TLL (+10.00) became TRR (-10.00)\n" in text  # the old consequent and the new
    assert "pitch network: membership functions that moved most\n  (none moved)" in text
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "nope")])
    assert exit_info.value.code == 2


def test_explain_gives_a_mirrored_networks_rules_as_the_mean_over_their_mirror_images(tmp_path):
    """With ``net.mirror``, a rule's consequent alone is not what flies: rule 0 (S1, S2, S3 in I, T_H in NB) and
    its mirror image m (T_H in PB) fly (w_0 - w_m) / 2 plus the expert's tie-break (w0_0 + w0_m) / 2. By hand:
    w_0 moved by -6 deg and w_m left at the expert's gives w0_0 - 3 (the expert's TLL, +10, becomes +7)."""
    from fnn_torch.explain import explain
    from fnn_torch.training.checkpoint import save_checkpoint

    spec = model_spec(V, S, AUVNetConfig(mirror=("horizontal",)), RULES)
    model = build_model(spec)
    save_checkpoint(tmp_path / "expert.pt", model, spec)
    heading = model.nets["heading"]
    assert float(heading.w[0, 0]) == 10.0
    with torch.no_grad():
        heading.w[0, 0] -= 6.0
    save_checkpoint(tmp_path / "model.pt", model, spec)
    text = explain(tmp_path, top=1)
    assert "heading network: mirror-symmetric by construction (horizontal)" in text
    assert "-> TLL (+10.00) became +7.00 (near TL)\n" in text and "clipped" not in text
    with torch.no_grad():  # beyond the 10 deg limit: said, with the limits
        heading.w[0, 0] = 36.0  # (36 - w_m) / 2 + (10 + w_m) / 2 = 23
    save_checkpoint(tmp_path / "model.pt", model, spec)
    assert ("-> TLL (+10.00) became +23.00 (near TLL), beyond the limits [-10, 10]: it flies as +10 (clipped)"
            in explain(tmp_path, top=1))


def test_traps_close_the_track_ahead_in_their_own_stream_and_never_the_suites():
    """Dead ends and U-traps of random size join the training worlds without changing the others,
    reproducibly: a ray from the start along the track meets the closed end inside the stated range, rays
    to either side inside the trap meet its walls, and none is the suite's or the validation set's."""
    from fnn_torch.sim.scenarios import START, edge_set, suite, validation_set
    from fnn_torch.sim.world import World

    traps = _added_worlds("traps_per_generation", 3, "trap")
    assert all(s.trap for s in traps)
    world = World.from_environments([s.env for s in traps])
    n = len(traps)
    envs = np.arange(n)
    ahead = world.ray_cast(envs, np.tile(START, (n, 1)), np.tile([1.0, 0.0, 0.0], (n, 1)), 1000.0)
    assert ((ahead >= 260.0 - 1e-6) & (ahead <= 340.0 + 1e-6)).all()  # the closed end, across the track
    inside = np.stack([ahead - 10.0, np.full(n, START[1]), np.full(n, START[2])], axis=1)
    for side in (1.0, -1.0):  # the walls, 10-65 m to either side
        wall = world.ray_cast(envs, inside, np.tile([0.0, side, 0.0], (n, 1)), 1000.0)
        assert ((wall >= 10.0) & (wall <= 65.0)).all()
    known = {s.env for s in suite() + validation_set() + edge_set()}
    assert not known & {s.env for s in traps}


def test_climbs_stand_on_the_track_in_the_vertical_plane_in_their_own_stream():
    """Tall vertical-plane obstacles join the training worlds without changing the others, reproducibly: a
    ray from the start along the track meets each 150-300 m ahead (a sphere's near face or a box's front),
    its top stands 8-30 m above the cruise depth, and none is the suite's or the validation set's."""
    from fnn_torch.sim.scenarios import START, suite, validation_set
    from fnn_torch.sim.world import World

    climbs = _added_worlds("climbs_per_generation", 4, "climb")
    assert all(s.plane == "vertical" for s in climbs)
    world = World.from_environments([s.env for s in climbs])
    n = len(climbs)
    envs = np.arange(n)
    ahead = world.ray_cast(envs, np.tile(START, (n, 1)), np.tile([1.0, 0.0, 0.0], (n, 1)), 1000.0)
    assert ((ahead >= 150.0) & (ahead <= 300.0)).all()
    tops = np.full(n, -np.inf)
    for dx in np.arange(0.0, 101.0, 1.0):  # rays straight down from 100 m above the cruise depth, along it
        above = np.stack([ahead + dx, np.full(n, START[1]), np.full(n, START[2] + 100.0)], axis=1)
        tops = np.maximum(tops, 100.0 - world.ray_cast(envs, above, np.tile([0.0, 0.0, -1.0], (n, 1)), 1000.0))
    assert ((tops >= 8.0 - 1e-6) & (tops <= 30.0 + 1e-6)).all()  # each top 8-30 m above the cruise depth
    known = {s.env for s in suite() + validation_set()}
    assert not known & {s.env for s in climbs}


def test_bad_closed_loop_settings_are_refused_naming_the_field():
    from fnn_torch.training.closed_loop import FlightFaults

    with pytest.raises(ValueError, match=r"ClosedLoopConfig.method must be one of \('cmaes', 'filtered', 'none'\)"):
        ClosedLoopConfig(method="sgd")
    with pytest.raises(ValueError, match=r"ClosedLoopConfig.popsize must be an int >= 2, got 1"):
        ClosedLoopConfig(popsize=1)
    with pytest.raises(ValueError, match=r"ClosedLoopConfig.sigma0 must be a finite number > 0"):
        ClosedLoopConfig(sigma0=-1.0)
    with pytest.raises(ValueError, match=r"FlightFaults.prob must be a probability in \[0, 1\]"):
        FlightFaults(prob=2.0)
    with pytest.raises(ValueError, match=r"unknown world families \['tunnel'\]; the families are \['ahead'"):
        ClosedLoopConfig(hold_out=("tunnel",))
    with pytest.raises(ValueError, match=r"families: \['clutter'\] have counts of their own"):
        ClosedLoopConfig(families={"clutter": 3})
    with pytest.raises(ValueError, match=r"counts must be integers >= 0, got \{'arch': -1\}"):
        ClosedLoopConfig(families={"arch": -1})


def test_only_the_networks_being_trained_move(tmp_path):
    model = expert()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    cfg = dataclasses.replace(TINY, generations=1, clutter_per_generation=1)
    from fnn_torch.sim.scenarios import validation_set

    train_closed_loop(model, cfg, V, S, 2, validation_set(clutter_seeds=1), tmp_path, log=lambda *_: None,
                      networks=("speed",))
    assert ParameterVector(model, cfg, ("speed",)).n == 15 * 2 + 243
    after = model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before if k.startswith(("nets.heading.", "nets.pitch.")))


def open_water_grid(max_speed_mps: float = 4.0) -> tuple:
    """Every sonar at D, far above the bottom: goal bearings -180..180 deg (5 deg), elevations -60..60 deg
    (5 deg), speeds 0..max (1 m/s)."""
    th, tv, v = np.meshgrid(np.arange(-180.0, 181.0, 5.0), np.arange(-60.0, 61.0, 5.0),
                            np.linspace(0.0, max_speed_mps, 5), indexing="ij")
    n = th.size
    return (np.full((n, 5), S.range_m), np.stack([th.ravel(), tv.ravel()], axis=1), v.reshape(-1, 1),
            np.full((n, 1), np.inf))


def test_pinned_candidates_fly_the_references_open_water_commands_exactly():
    """``pin_open_water``: from a start whose every parameter moved, any parameter vector (large ones too)
    decodes to networks that command exactly what the expert rules command on the open-water grid (to
    float64 rounding, and to float32's in the torch model that ships it), while near an obstacle they still
    differ; the target-angle MFs (7 per angle input, c and sigma each) leave the vector."""
    from fnn_torch.models.auv import TorchController

    start, rules = expert(), expert()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in start.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g) * p.abs().mean())
    pv = ParameterVector(start, TINY)
    n = pv.n
    pv.pin_open_water(rules)
    assert pv.n == n - 2 * (7 + 7)
    grid = open_water_grid()
    want = ParameterVector(rules, TINY).controller(np.zeros((1, n)))(*grid)
    unpinned = ParameterVector(start, TINY).controller(np.zeros((1, n)))(*grid)
    assert np.abs(unpinned - want)[:, :2].max() > 1.0  # the start alone does not pursue as the rules do
    near = (np.array([[50.0, 50.0, 20.0, 50.0, 50.0]]), np.array([[0.0, 0.0]]), np.array([[3.0]]))
    rng = np.random.default_rng(1)
    for theta in (np.zeros(pv.n), rng.standard_normal(pv.n), 3.0 * rng.standard_normal(pv.n)):
        got = pv.controller(theta[None])(*grid)
        assert np.abs(got - want).max() < 1e-9
        shipped = TorchController(pv.model_with(start, theta))(*grid)
        assert np.abs(shipped - want).max() < 1e-4
        assert not np.allclose(pv.controller(theta[None])(*near), ParameterVector(rules, TINY).controller(
            np.zeros((1, n)))(*near), atol=1e-3)


def test_the_stage_ships_a_controller_that_pursues_as_its_reference_in_open_water(tiny_run):
    """The tiny stage (``exact_open_water`` by default; the reference is its start, the expert rules) returns
    a model whose open-water commands are the rules' on the whole grid, whatever generation it kept."""
    from fnn_torch.models.auv import TorchController

    model = tiny_run[0]
    grid = open_water_grid()
    assert np.abs(TorchController(model)(*grid) - TorchController(expert())(*grid)).max() < 1e-4


@pytest.mark.parametrize("plane, net, beams, angle, out", [("horizontal", "heading", (0, 1), 0, 0),
                                                          ("vertical", "pitch", (3, 4), 1, 1)])
def test_mirror_ties_make_what_is_learned_mirror_equivariant(plane, net, beams, angle, out):
    """``tie_mirror``: from a start whose rules are mirror-symmetric (the expert's heading or pitch consequents
    made antisymmetric), every parameter vector, large ones too, commands the negated H (P) in the mirrored
    world (the two beams swapped, the target angle negated), to float64 rounding, and the other two commands
    unchanged: exactly for the untied output, within 0.05 m/s for V (the monotone projection, applied after
    the ties, breaks them by a few cm/s). The vector holds 199 fewer numbers."""
    model = expert()
    n = model.nets[net]
    table, mfs = n.rule_table.numpy(), n.config.n_mfs
    rows = {tuple(r): i for i, r in enumerate(table)}
    ia, ib = (0, 1) if net == "heading" else (1, 2)  # the beams' positions among the network's inputs
    with torch.no_grad():
        w = n.w[:, 0].clone()
        for i, r in enumerate(table):
            m = list(r)
            m[ia], m[ib], m[3] = r[ib], r[ia], mfs[3] - 1 - r[3]
            n.w[i, 0] = (w[i] - w[rows[tuple(m)]]) / 2.0
    cfg = dataclasses.replace(TINY, exact_open_water=False)
    pv = ParameterVector(model, cfg)
    before = pv.n
    pv.tie_mirror(plane)
    assert pv.n == before - 199
    rng = np.random.default_rng(0)
    sonar = rng.uniform(0.0, 60.0, (3000, 5))
    sonar[rng.random((3000, 5)) < 0.3] = S.range_m
    target = np.stack([rng.uniform(-180.0, 180.0, 3000), rng.uniform(-60.0, 60.0, 3000)], axis=1)
    speed, alt = rng.uniform(0.0, 4.0, (3000, 1)), np.full((3000, 1), 1e3)
    mirrored_sonar, mirrored_target = sonar.copy(), target.copy()
    mirrored_sonar[:, list(beams)] = sonar[:, list(beams[::-1])]
    mirrored_target[:, angle] *= -1.0
    other = 1 - out  # H <-> P: the command the mirror leaves alone
    for theta in (np.zeros(pv.n), rng.standard_normal(pv.n), 3.0 * rng.standard_normal(pv.n)):
        g = pv.controller(theta[None])
        a, b = g(sonar, target, speed, alt), g(mirrored_sonar, mirrored_target, speed, alt)
        assert np.abs(a[:, out] + b[:, out]).max() < 1e-9
        assert np.abs(a[:, other] - b[:, other]).max() < 1e-9
        assert np.abs(a[:, 2] - b[:, 2]).max() < 0.05


def test_an_unknown_mirror_plane_is_refused():
    with pytest.raises(ValueError, match="plane must be one of"):
        ParameterVector(expert(), TINY).tie_mirror("diagonal")


def test_an_estimate_is_kept_only_if_no_kind_of_validation_world_loses():
    """``family_losses`` by hand: one more collision in a kind is a loss (``collision_alpha`` 0, the stage's rule
    when validation flies its own kinds); with every family validated, more collisions are a loss beyond the
    noise (a one-sided sign test at 25 %: 2 more of 2 changed, p = 1/4, is; 1 of 1, p = 1/2, and 3 of 4,
    p = 5/16, are not); fewer goals are a loss beyond the noise (the sign test at 5 %: 5 lost of 5 changed,
    p = 1/32; 4 of 4, p = 1/16, is not)."""
    from fnn_torch.training.closed_loop.stage import family_losses, flight_kind

    assert [flight_kind(n) for n in ("held-out clutter 2", "clutter_101+disturbed", "block_vertical_230_60_+12",
                                     "held-out open_3_0", "sphere_vertical_20_-6+disturbed")] == [
        "clutter", "clutter", "block", "open", "sphere"]
    kinds = ["a"] * 6 + ["b"] * 6
    start = {"collided": [False] * 12, "reached": [True] * 12}
    same = {"collided": np.zeros(12, bool), "reached": np.ones(12, bool)}
    assert family_losses(kinds, same, start) == []
    one = {"collided": np.eye(12, dtype=bool)[7], "reached": np.ones(12, bool)}
    assert family_losses(kinds, one, start) == ["b: 1 collisions against 0"]
    assert family_losses(kinds, one, start, collision_alpha=0.25) == []
    two = {"collided": np.eye(12, dtype=bool)[7] | np.eye(12, dtype=bool)[9], "reached": np.ones(12, bool)}
    assert family_losses(kinds, two, start, collision_alpha=0.25) == ["b: 2 collisions against 0"]
    three_of_four = {"collided": np.isin(np.arange(12), [0, 1, 2]), "reached": np.ones(12, bool)}
    assert family_losses(kinds, three_of_four, {"collided": np.isin(np.arange(12), [3]), "reached": [True] * 12},
                         collision_alpha=0.25) == []
    four = {"collided": np.zeros(12, bool), "reached": np.array([False] * 4 + [True] * 8)}
    five = {"collided": np.zeros(12, bool), "reached": np.array([False] * 5 + [True] * 7)}
    assert family_losses(kinds, four, start) == []
    assert family_losses(kinds, five, start) == ["a: 1 goals against 6"]
