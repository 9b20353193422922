"""bench.rl's PPO baseline: a policy trained for a few seconds exports as a controller file that passes the
contract's checks, equals the policy, keeps the contract's limits, and flies in evaluate."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

from fnn_torch.bench.rl import export_policy, train_ppo
from fnn_torch.runtime import OnnxController
from fnn_torch.sim.families import draw
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.training.closed_loop.objective import Objective


@pytest.fixture(scope="module")
def ppo_file(tmp_path_factory):
    vehicle, sonar = VehicleParams(), SonarConfig()
    flights = draw("wall", 0, 4) + draw("vertical", 0, 4)
    model, _ = train_ppo(flights, np.zeros(len(flights), dtype=bool), vehicle, sonar, Objective(),
                          steps=2 * 16 * 32, seed=0, envs=16)
    assert model.num_timesteps == 2 * 16 * 32  # two rollouts of 16 vehicles x 32 periods, counted per vehicle
    path = tmp_path_factory.mktemp("rl") / "ppo.onnx"
    return export_policy(model, vehicle, sonar, path, run="test"), vehicle


def test_the_ppo_file_is_a_contract_2_controller_equal_to_its_policy(ppo_file):
    info, vehicle = ppo_file
    ctrl = OnnxController.load(info["path"])
    assert ctrl.metadata.contract == "fnn_torch.controller/2" and ctrl.reads_altitude and not ctrl.stateful
    assert ctrl.metadata.max_speed_mps == vehicle.max_speed_mps and ctrl.metadata.stop_margin_m == 3.0
    assert info["parity"] <= 1e-3
    assert info["parameters"] == (9 * 64 + 64) + (64 * 64 + 64) + (64 * 3 + 3)  # the actor: 9 -> 64 -> 64 -> 3


def test_the_ppo_file_keeps_the_contract_s_limits_on_any_reading(ppo_file):
    info, vehicle = ppo_file
    ctrl = OnnxController.load(info["path"])
    rng = np.random.default_rng(1)
    n = 2000
    sonar = rng.uniform(-5.0, 70.0, (n, 5)).astype(np.float32)
    sonar[rng.random((n, 5)) < 0.05] = np.nan
    target = rng.uniform(-400.0, 400.0, (n, 2)).astype(np.float32)
    speed = rng.choice([np.nan, np.inf, 0.0, 2.0, 9.0], (n, 1)).astype(np.float32)
    altitude = rng.choice([np.nan, np.inf, 1.0, 2.9, 50.0], (n, 1)).astype(np.float32)
    h, p, v = ctrl.step(sonar, target, speed, altitude).T
    assert np.isfinite([h, p, v]).all()
    assert (np.abs(h) <= vehicle.max_heading_change_deg + 1e-5).all()
    assert (np.abs(p) <= vehicle.max_pitch_change_deg + 1e-5).all()
    assert ((v >= 0.0) & (v <= vehicle.max_speed_mps + 1e-5)).all()
    low = ~(altitude[:, 0] >= vehicle.min_altitude_m)  # NaN reads as 0 m: below the floor
    assert (p[low] >= 0.0).all()
    assert (v[np.isnan(sonar[:, 2])] <= 1e-6).all()  # an invalid forward reading stops the vehicle


def test_evaluate_flies_the_ppo_file(ppo_file, tmp_path, capsys):
    from fnn_torch.evaluate import main

    main([ppo_file[0]["path"], "--scenario", "paper_horizontal", "--no-plots", "--one-process",
          "--out", str(tmp_path)])
    said = capsys.readouterr().out
    assert "controller: " in said and "of 1" in said
    assert list(tmp_path.glob("*/*/metrics.json")) or list(tmp_path.glob("*/metrics.json"))


def test_the_sb3_adapter_passes_ended_flights_as_sb3_expects():
    """Unit boxes both ways; a flight that ends hands SB3 its last observation, and a timeout is marked truncated
    (SB3 bootstraps it) while a collision is not."""
    import dataclasses

    from fnn_torch.gym import AUVAvoidVectorEnv
    from fnn_torch.gym.sb3 import SB3VecEnv
    from fnn_torch.sim.scenarios import open_water, wall

    flights = [dataclasses.replace(open_water(), max_time_s=20.0), dataclasses.replace(wall(), max_time_s=200.0)]
    venv = SB3VecEnv(AUVAvoidVectorEnv(2, scenarios=flights), seed=0)
    assert venv.observation_space.low.min() == -1.0 and venv.action_space.high.max() == 1.0
    np.testing.assert_allclose(venv.physical([[-1.0, 1.0, 1.0]]), [[-10.0, 10.0, 4.0]])
    obs = venv.reset()
    assert obs.shape == (2, 9) and np.abs(obs).max() <= 1.0
    ended = {}
    for _ in range(120):
        venv.step_async(np.array([[0.0, 0.0, 1.0]] * 2, dtype=np.float32))  # straight on at full speed
        _, _, dones, infos = venv.step_wait()
        for i in np.flatnonzero(dones):
            ended.setdefault(i, infos[i])
        if len(ended) == 2:
            break
    assert ended[0]["outcome"] == "timeout" and ended[0]["TimeLimit.truncated"]
    assert ended[1]["outcome"] == "collision" and not ended[1]["TimeLimit.truncated"]
    assert all(np.abs(e["terminal_observation"]).max() <= 1.0 for e in ended.values())
    assert ended[1]["terminal_observation"][2] < -0.9  # S3 sees the wall it hit: ~0 m, scaled to ~-1
