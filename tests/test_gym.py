"""The Gymnasium environments (fnn_torch.gym): the checker, the vector env against run_episodes, the reward against
the closed-loop objective, reproducibility, bad options, the spaces."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from fnn_torch.gym import ENV_ID, AUVAvoidEnv, AUVAvoidVectorEnv  # noqa: E402  (registers the id)
from fnn_torch.sim.controllers import PotentialField  # noqa: E402
from fnn_torch.sim.episode import run_episodes  # noqa: E402
from fnn_torch.sim.scenarios import Disturbance, clutter, paper, single_obstacle, sphere, u_trap, wall_gap  # noqa: E402
from fnn_torch.sim.sonar import SonarConfig  # noqa: E402
from fnn_torch.sim.vehicle import VehicleParams  # noqa: E402
from fnn_torch.training.closed_loop.flights import Lagged  # noqa: E402
from fnn_torch.training.closed_loop.objective import Objective, flight_scores  # noqa: E402

FAULTS = Disturbance(noise_std_m=1.0, dropout_prob=0.1, spurious_prob=0.02, current_mps=(0.0, 0.3, 0.0))


def flights(max_time_s: float = 200.0) -> list:
    """Eight flights of different lengths (some collide early, some reach, some time out), half with sonar faults
    and a current, one along a track with waypoints: the vehicles that end first restart while the others fly
    on."""
    dogleg = dataclasses.replace(single_obstacle(-8.0, 12.0), waypoints=((150.0, 300.0, 200.0), (330.0, 210.0, 200.0)))
    base = [paper("horizontal"), single_obstacle(5.0), wall_gap(), u_trap(), clutter(3), sphere("vertical"),
            dogleg, paper("vertical")]  # a track with waypoints among straight ones: the guidance restarts too
    out = [dataclasses.replace(s, max_time_s=max_time_s) for s in base]
    return [s.with_disturbance(FAULTS) if k % 2 else s for k, s in enumerate(out)]


class Float32(PotentialField):
    """The potential field given its readings as the observation Box holds them: float32."""

    def __call__(self, sonar, target_angle, speed):
        f32 = (np.asarray(a, dtype=np.float32).astype(np.float64) for a in (sonar, target_angle, speed))
        return super().__call__(*f32)


def fly_vector(envs, controller, n_steps: int, seed: int):
    """Step ``envs`` with ``controller``'s commands on its observations: each sub-environment's first flight, as
    (positions (T_i, 3), summed reward, outcome), once every first flight has ended."""
    obs, _ = envs.reset(seed=seed)
    n = envs.num_envs
    pos, total, outcome = [[] for _ in range(n)], np.zeros(n), [None] * n
    for _ in range(n_steps):
        action = controller(obs[:, :5], obs[:, 5:7], obs[:, 7:8])
        obs, reward, terminated, truncated, info = envs.step(action)
        for i in range(n):
            if outcome[i] is not None:
                continue
            ended = terminated[i] or truncated[i]
            last = info["final_info"] if ended else info
            pos[i].append(last["position_m"][i])
            total[i] += reward[i]
            if ended:
                outcome[i] = last["outcome"][i]
        if all(o is not None for o in outcome):
            break
    return [np.array(p) for p in pos], total, outcome


@pytest.mark.parametrize("dynamics", ["kinematic", "remus100"])
def test_the_vector_env_flies_the_trajectories_of_run_episodes(dynamics):
    """Exact: the same positions to the last bit, flight by flight, while the vehicles that end first restart."""
    vehicle, sonar = VehicleParams(dynamics=dynamics), SonarConfig()
    scenarios = flights(300.0 if dynamics == "remus100" else 200.0)
    ctrl = Float32(vehicle, sonar)
    batch = run_episodes(scenarios, ctrl, vehicle, sonar, seed=11, path_ratio=False)
    envs = gym.make_vec(ENV_ID, num_envs=len(scenarios), vectorization_mode="vector_entry_point",
                        scenarios=scenarios, vehicle=dynamics)
    pos, total, outcome = fly_vector(envs, ctrl, int(batch.n_steps.max()) + 1, seed=11)
    assert len(set(batch.n_steps.tolist())) > 3  # flights of different lengths: restarts happen mid-flight
    for i in range(len(scenarios)):
        assert len(pos[i]) == batch.n_steps[i], scenarios[i].name
        np.testing.assert_array_equal(pos[i], batch.pos[1:batch.n_steps[i] + 1, i], err_msg=scenarios[i].name)
        assert outcome[i] == batch.outcome(i).removesuffix(", stalled")
    assert {"goal", "collision", "timeout"} <= set(outcome)
    # the summed reward of each flight is its closed-loop objective
    np.testing.assert_allclose(total, flight_scores(batch, Objective(), vehicle), rtol=0, atol=1e-9)


def test_the_summed_reward_is_the_objective_with_lag_and_other_weights():
    """The stage's latency fault (a flight one period late) and non-default weights: still the objective."""
    vehicle, sonar = VehicleParams(), SonarConfig()
    scenarios = flights()
    lagged = np.array([k % 3 == 0 for k in range(len(scenarios))])
    weights = Objective(goal=2.0, collision=20.0, time=1.0, clearance=3.0, margin_m=12.0, effort=0.5, progress=2.0)
    ctrl = Float32(vehicle, sonar)
    batch = run_episodes(scenarios, Lagged(ctrl, lagged), vehicle, sonar, seed=4, path_ratio=False)
    envs = AUVAvoidVectorEnv(len(scenarios), scenarios=scenarios, lagged=lagged, objective=weights)
    _, total, _ = fly_vector(envs, ctrl, 200, seed=4)
    np.testing.assert_allclose(total, flight_scores(batch, weights, vehicle), rtol=0, atol=1e-9)


def test_check_env_passes_and_the_id_is_registered():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, vehicle="remus100", faults="combined")
    assert isinstance(env.unwrapped, AUVAvoidEnv)
    check_env(env.unwrapped, skip_render_check=True)
    envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(envs, AUVAvoidVectorEnv)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP


def rollout(env, seed: int, steps: int, options=None) -> tuple[np.ndarray, np.ndarray]:
    """Observations and rewards of ``steps`` steps of seeded random actions (the vector env's shape)."""
    obs, _ = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(0)
    space = getattr(env, "single_action_space", env.action_space)
    n = getattr(env, "num_envs", None)
    seen, paid = [obs], []
    for _ in range(steps):
        a = rng.uniform(space.low, space.high, (n or 1, 3)).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(a if n else a[0])
        seen.append(obs)
        paid.append(reward)
        if not n and (terminated or truncated):
            break
    return np.array(seen), np.array(paid)


@pytest.mark.parametrize("vector", [False, True])
def test_reset_with_a_seed_gives_the_same_flights(vector):
    """Fresh family worlds with the combined faults and lag: the same seed, the same flights (autoresets too);
    another seed, other ones."""
    options = {"families": ("wall", "clutter", "vertical"), "faults": "combined", "lagged": 0.3}
    env = AUVAvoidVectorEnv(16, **options) if vector else AUVAvoidEnv(**options)
    a, ra = rollout(env, 7, 160)
    b, rb = rollout(env, 7, 160)
    c, _ = rollout(env, 8, 160)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_options_of_reset_replace_the_constructor_s_and_stay_and_resets_take_the_next_flight():
    env = AUVAvoidEnv()
    _, info = env.reset(seed=0, options={"scenarios": "suite", "vehicle": "remus100"})
    assert info["scenario"] == "paper_horizontal" and env.settings.vehicle.dynamics == "remus100"
    assert [env.reset()[1]["scenario"] for _ in range(2)] == ["paper_vertical", "paper_free"]  # the suite in order
    _, info = env.reset(seed=1)
    assert info["scenario"] == "paper_horizontal"  # a seed starts the order again
    assert env.settings.vehicle.dynamics == "remus100"


@pytest.mark.parametrize(("options", "says"), [
    ({"familes": ("wall",)}, "unknown option(s) ['familes']"),
    ({"families": ("walls",)}, "unknown world families"),
    ({"families": "wall", "scenarios": "suite"}, "not both"),
    ({"scenarios": "suit"}, "unknown scenario set 'suit'"),
    ({"scenarios": [1, 2]}, "list of Scenario"),
    ({"vehicle": "remus"}, "vehicle must be one of"),
    ({"faults": {"noise": 1.0}}, "unknown fault levels ['noise']"),
    ({"faults": {"noise_std_m": -1.0}}, "Disturbance.noise_std_m must be a finite number >= 0, got -1.0"),
    ({"faults": {"current_mps": "strong"}}, "fault levels must be numbers"),
    ({"faults": "strong"}, "faults must be None, 'combined'"),
    ({"lagged": 1.5}, "AUVAvoidSettings.lagged must be a probability in [0, 1], got 1.5"),
    ({"lagged": [True, False]}, "one flag (True or False) per scenario"),
    ({"limits": "yes"}, "AUVAvoidSettings.limits must be true or false, got 'yes'"),
    ({"sonar": {"range_m": 40}}, "sonar must be a SonarConfig"),
    ({"objective": {"goal": 1}}, "lacks"),
])
def test_bad_options_are_refused_naming_the_problem(options, says):
    with pytest.raises(ValueError) as err:
        AUVAvoidEnv(**options)
    assert says in str(err.value)
    env = AUVAvoidEnv()
    with pytest.raises(ValueError) as err:
        env.reset(seed=0, options=options)
    assert says in str(err.value)


def test_bad_num_envs_and_steps_out_of_order_are_refused():
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        AUVAvoidVectorEnv(0)
    with pytest.raises(RuntimeError, match="before reset"):
        AUVAvoidEnv().step(np.zeros(3, dtype=np.float32))


def test_observations_and_actions_lie_in_their_spaces_with_the_contract_s_limits():
    vehicle = VehicleParams(max_speed_mps=3.0, max_heading_rate_dps=8.0)
    envs = AUVAvoidVectorEnv(32, vehicle=vehicle, faults="combined", sonar=SonarConfig(range_m=40.0))
    space = envs.single_action_space
    assert space.low.tolist() == [-8.0, -10.0, 0.0] and space.high.tolist() == [8.0, 10.0, 3.0]
    assert envs.single_observation_space.high.tolist() == [40.0] * 5 + [180.0, 180.0, 3.0, 100.0]
    seen, _ = rollout(envs, 3, 120)
    assert all(envs.single_observation_space.contains(o) for o in seen.reshape(-1, 9))
    assert seen[..., :5].min() < 40.0  # the sonars saw something


def test_limits_bound_the_command_as_a_controller_file_does():
    """With limits=True, a vehicle flying full speed at a wall is held by the stop envelope and never hits it."""
    from fnn_torch.sim.scenarios import wall

    env = AUVAvoidVectorEnv(1, scenarios=[dataclasses.replace(wall(), max_time_s=100.0)], limits=True)
    env.reset(seed=0)
    full = np.array([[0.0, 0.0, 4.0]], dtype=np.float32)
    for _ in range(101):
        _, _, terminated, truncated, info = env.step(full)
        assert not terminated[0]
        if truncated[0]:
            break
    assert info["final_info"]["outcome"][0] == "timeout"
    assert info["final_info"]["min_clearance_m"][0] >= 2.9  # the 3 m margin, to the sampling of the clearance


def test_without_gymnasium_the_import_says_how_to_install_it():
    code = ("import sys; sys.modules['gymnasium'] = None\n"
            "try:\n import fnn_torch.gym\nexcept ImportError as e:\n print(e)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert 'pip install "fnn_torch[gym]"' in out
