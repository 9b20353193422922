"""Deep RL, the baseline a user would pick instead: PPO on ``fnn_torch/AUVAvoid-v0`` against the fuzzy controller.

    python -m fnn_torch.bench.rl [RUN] [--budgets 1 10] [--envs 512] [--worlds 10] [--repeats 1] [-o DIR]

PPO (stable-baselines3, an MLP policy on the environment's observation: the controller contract's inputs)
trains through ``fnn_torch.gym.sb3.SB3VecEnv`` on what the run's closed-loop stage trained on: the same
``training_flights`` of every generation (the same worlds with the same fault draws and lagged flights), the
same vehicle and the training's sonar noise rule, flown in turn; the reward is the stage's objective per
period, and the action passes the contract's limits (the altitude floor, the stop envelope), as the file will.
Each budget is a multiple of the vehicle-steps the run's stage flew (``result.json``; 1 and 10 by default).
Each policy is exported as a ``fnn_torch.controller/2`` file (``export_policy``: the clean-up of the inputs, the
scaling, the deterministic actor and the limits in one graph), checked as ``OnnxController.load`` checks a
controller and against the policy it was made of, and flown exactly as ``evaluate`` flies a contract-2 file
(``runtime.flown``: behind the 2-period sonar hold and the trap escape), next to the run's ``controller.onnx``
and ``expert.onnx``: the suite (84 flights), the fault sweep (``faults.fault_sweep``, each level ``--repeats``
times), and ``--worlds`` fresh worlds of every family the stage never trained on, calm and under the combined
fault (``bench.generalise``). Also: vehicle-steps and wall time of the training (the fuzzy controller's: its
stage's, as the run's ``result.json`` recorded them; PPO's: measured here), parameters (the fuzzy networks' c,
sigma and w; PPO's actor, which is what the file holds), the numbers each file stores, and the step latency of
each file (``OnnxController.step``, batch 1, best of interleaved rounds). Writes ``rl.json`` and
``rl.md`` into ``-o`` (default: a new folder under runs/bench_rl/); ``python -m fnn_torch.report record rl --
python -m fnn_torch.bench.rl ...`` keeps the JSON as docs/data/rl.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from fnn_torch.bench import report

RUN = "runs/v9_s0"
#: PPO's settings: 512 vehicles x 32 periods a rollout, minibatches of 8192, 4 epochs, a 64-64 tanh MLP
PPO = {"n_steps": 32, "batch_size": 8192, "n_epochs": 4, "learning_rate": 3e-4, "gamma": 0.995, "gae_lambda": 0.95,
       "clip_range": 0.2, "ent_coef": 0.0}
NET_ARCH = [64, 64]
FILES = {"trained": "controller.onnx", "expert": "expert.onnx"}


def training_setup(run_dir: Path):
    """The run's job, its stage's flights of every generation (scenarios and lag flags, in order), the
    vehicle-steps and seconds its stage flew."""
    from fnn_torch.config import build_job, saved_config
    from fnn_torch.training.closed_loop.flights import training_flights, training_sonar

    job = build_job(saved_config(str(run_dir)))
    cfg = job.closed_loop
    flights, lagged = [], []
    for g in range(cfg.generations):
        worlds, lag = training_flights(cfg, g)
        flights += worlds
        lagged.append(lag)
    stage = json.loads((run_dir / "result.json").read_text())["selection"]["closed_loop"]
    sonar = training_sonar(job.sonar, cfg.faults)
    return job, sonar, flights, np.concatenate(lagged), int(stage["vehicle_steps"]), float(stage["seconds"])


def train_ppo(flights, lagged, vehicle, sonar, objective, steps: int, seed: int, envs: int):
    """PPO trained for ``steps`` vehicle-steps (rounded up to whole rollouts) on ``flights`` in turn; (model,
    seconds)."""
    import torch
    from stable_baselines3 import PPO as Algorithm
    from stable_baselines3.common.vec_env import VecNormalize

    from fnn_torch.gym import AUVAvoidVectorEnv
    from fnn_torch.gym.sb3 import SB3VecEnv

    torch.set_num_threads(1)  # a 64-64 MLP: one thread, the machine's other core for the others
    order = np.random.default_rng(seed).permutation(len(flights))  # the generations mixed, each flight once a turn
    env = AUVAvoidVectorEnv(envs, scenarios=[flights[i] for i in order], lagged=lagged[order], vehicle=vehicle,
                            sonar=sonar, limits=True, objective=objective)
    venv = VecNormalize(SB3VecEnv(env, seed=seed), norm_obs=False, norm_reward=True, gamma=PPO["gamma"])
    settings = PPO | {"batch_size": min(PPO["batch_size"], PPO["n_steps"] * envs)}  # a tiny run: one minibatch
    model = Algorithm("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
                      policy_kwargs={"net_arch": NET_ARCH}, **settings)
    t0 = time.perf_counter()
    model.learn(steps)
    return model, time.perf_counter() - t0


def policy_graph(model, vehicle, sonar):
    """The torch module a policy's file computes: the contract's input clean-up, the environment's observation
    (``gym.spaces``) scaled as the policy saw it, the deterministic actor, the action scaled back, the limits."""
    import torch

    from fnn_torch import contract
    from fnn_torch.gym.spaces import action_bounds, observation_bounds, unit_box

    obs_c, obs_h = unit_box(*observation_bounds(vehicle, sonar))
    lo, hi = action_bounds(vehicle)
    act_c, act_h = unit_box(lo, hi)
    policy = model.policy

    class PolicyGraph(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.actor, self.head = policy.mlp_extractor.policy_net, policy.action_net
            for name, value in (("obs_c", obs_c), ("obs_h", obs_h), ("act_c", act_c), ("act_h", act_h), ("lo", lo),
                                ("hi", hi), ("lift", [0.0, -lo[1], 0.0])):
                self.register_buffer(name, torch.tensor(np.asarray(value), dtype=torch.float32))

        def forward(self, sonar_m, target_angle, speed, altitude):
            d = contract.clean_sonar(sonar_m, sonar.range_m)
            v = contract.clean_speed(speed, vehicle.min_speed_mps, vehicle.max_speed_mps)
            a = torch.clamp(contract.clean_altitude(altitude), 0.0, sonar.altimeter_range_m)
            obs = torch.cat([d, contract.clean_angle(target_angle), v, a], dim=1)
            u = torch.clamp(self.head(self.actor((obs - self.obs_c) / self.obs_h)), -1.0, 1.0)
            return contract.limit_command(self.act_c + self.act_h * u, self.lo, self.hi, self.lift, sonar_m, altitude,
                                          vehicle.min_altitude_m, sonar.range_m, vehicle.stop(sonar))

    return PolicyGraph().eval()


def export_policy(model, vehicle, sonar, path: Path, run: str = "") -> dict:
    """Write ``model``'s deterministic policy as a ``fnn_torch.controller/2`` file (metadata as the export writes
    it for ``vehicle`` and ``sonar``), after ``onnx.checker``, ``OnnxController``'s contract checks and the
    parity against the policy itself (``policy_parity``); returns {path, parity, parameters}."""
    import io
    import warnings

    import onnx
    import torch

    from fnn_torch.contract import CONTRACT_V2, INPUTS, OUTPUTS
    from fnn_torch.export.onnx import OPSET, metadata
    from fnn_torch.io import atomic_write_bytes
    from fnn_torch.runtime import OnnxController

    graph = policy_graph(model, vehicle, sonar)
    names, outputs = [n for n, _ in INPUTS[CONTRACT_V2]], [n for n, _ in OUTPUTS[CONTRACT_V2]]
    buf = io.BytesIO()
    with warnings.catch_warnings():  # the TorchScript exporter, as export.onnx uses it
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(graph, tuple(torch.zeros(2, w) for _, w in INPUTS[CONTRACT_V2]), buf, input_names=names,
                          output_names=outputs, opset_version=OPSET, dynamo=False,
                          dynamic_axes={n: {0: "N"} for n in [*names, *outputs]})
    proto = onnx.load_from_string(buf.getvalue())
    for k, v in metadata(SimpleNamespace(vehicle=vehicle, sonar=sonar), run, CONTRACT_V2).items():
        proto.metadata_props.add(key=k, value=v)
    onnx.checker.check_model(proto)
    atomic_write_bytes(path, proto.SerializeToString())
    ctrl = OnnxController.load(path)  # the contract's checks: its inputs, outputs and metadata
    actor = sum(p.numel() for m in (graph.actor, graph.head) for p in m.parameters())
    return {"path": str(path), "parity": policy_parity(model, ctrl, vehicle, sonar),
            "parameters": int(actor), "parameters_with_critic": int(sum(p.numel() for p in model.policy.parameters()))}


def policy_parity(model, ctrl, vehicle, sonar, n: int = 1024, seed: int = 0) -> float:
    """Max |file - policy| of the command (deg, deg, m/s) over ``n`` random readings inside the observation's
    ranges: the file against SB3's deterministic ``predict`` on the environment's scaled observation, with the
    contract's limits applied in numpy; a RuntimeError above 1e-3."""
    from fnn_torch import contract
    from fnn_torch.gym.spaces import action_bounds, observation_bounds, unit_box

    low, high = observation_bounds(vehicle, sonar)
    rng = np.random.default_rng(seed)
    obs = rng.uniform(low, high, (n, len(low))).astype(np.float32)
    beams = obs[:, :5]
    beams[rng.random((n, 5)) < 0.3] = sonar.range_m  # beams without an echo, as most are
    got = ctrl.step(obs[:, :5], obs[:, 5:7], obs[:, 7:8], obs[:, 8:9])
    c, h = unit_box(low, high)
    u, _ = model.predict(((obs - c) / h).astype(np.float32), deterministic=True)
    lo, hi = action_bounds(vehicle)
    ac, ah = unit_box(lo, hi)
    want = contract.limit_command(ac + ah * np.clip(u, -1, 1), lo, hi, np.array([0.0, -lo[1], 0.0]), obs[:, :5],
                                  obs[:, 8:9], vehicle.min_altitude_m, sonar.range_m, vehicle.stop(sonar))
    err = float(np.max(np.abs(got - want)))
    if not err <= 1e-3:
        raise RuntimeError(f"the exported policy differs from the policy by {err:.3g} (> 1e-3)")
    return err


def fly_files(paths: dict[str, Path], worlds: int, repeats: int, families) -> dict:
    """Each file as ``evaluate`` flies it: the suite, the fault sweep and the held-out ``families``' fresh worlds."""
    from fnn_torch.bench.generalise import SEED, family_flights, outcomes
    from fnn_torch.evaluate import metadata_vehicle
    from fnn_torch.faults import fault_sweep
    from fnn_torch.runtime import OnnxController, flown
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import make_scenarios
    from fnn_torch.sim.sonar import SonarConfig

    files = {k: OnnxController.load(p) for k, p in paths.items()}
    meta = files["trained"].metadata
    vehicle = metadata_vehicle(meta)
    sonar = SonarConfig(range_m=meta.sonar_range_m, side_angle_deg=meta.sonar_side_angle_deg)
    ctrls = {k: flown(f) for k, f in files.items()}
    suite = make_scenarios("suite")
    out = {k: {"suite": outcomes(run_episodes(suite, c, vehicle, sonar, seed=0, path_ratio=False))}
           for k, c in ctrls.items()}
    rows = fault_sweep(ctrls, vehicle=vehicle, sonar=sonar, seed=0, repeats=repeats)
    for k in ctrls:
        mine = [r for r in rows if r["controller"] == k]
        out[k]["faults"] = {"flights": int(sum(r["episodes"] for r in mine)),
                            "goals": round(sum(r["success"] * r["episodes"] for r in mine)),
                            "collisions": round(sum(r["collision"] * r["episodes"] for r in mine))}
    flights = [s for fam in families for s in family_flights(fam, worlds, 1)]
    for k, c in ctrls.items():
        out[k]["held_out"] = outcomes(run_episodes(flights, c, vehicle, sonar, seed=SEED, path_ratio=False))
    return out


def latency_us(paths: dict[str, Path], rounds: int = 15) -> dict[str, dict[str, float]]:
    """Best microseconds per call of one vehicle's command, float32 readings, each file in turns with the others:
    ``file``, its ``OnnxController.step``; ``flown``, the whole stack ``evaluate`` flies (``runtime.flown``: a
    stateful file holds its hold and escape, a contract-2 file flies behind the numpy ones), called as the
    simulator calls it, with a batch of one."""
    from fnn_torch.bench.runtime import best_interleaved
    from fnn_torch.runtime import OnnxController, flown

    sonar, target = np.array([50, 50, 22.5, 50, 50], np.float32), np.array([12, -3], np.float32)
    speed, altitude = np.array([3.2], np.float32), np.array([35.0], np.float32)
    ctrls = {k: OnnxController.load(p) for k, p in paths.items()}
    stacks = {k: flown(c) for k, c in ctrls.items()}
    fns = {(k, "file"): (lambda c=c: c.step(sonar, target, speed, altitude)) for k, c in ctrls.items()}
    fns |= {(k, "flown"): (lambda c=c: c(sonar[None], target[None], speed[None], altitude[None]))
            for k, c in stacks.items()}
    best = best_interleaved(fns, 2000, rounds)
    return {k: {how: best[(k, how)] * 1e6 for how in ("file", "flown")} for k in paths}


def stored_values(path: Path) -> int:
    """The numbers a file stores: its initializers' and its constants' elements (weights, tables, limits)."""
    import onnx
    from onnx import numpy_helper

    proto = onnx.load(str(path))
    init = sum(numpy_helper.to_array(t).size for t in proto.graph.initializer)
    const = sum(numpy_helper.to_array(a.t).size for n in proto.graph.node if n.op_type == "Constant"
                for a in n.attribute if a.name == "value")
    return int(init + const)


def fuzzy_parameters(run_dir: Path) -> int:
    """The trained networks' parameters (c, sigma and w of the three networks) of the run's model.pt."""
    from fnn_torch.training.checkpoint import load_checkpoint

    model, _ = load_checkpoint(run_dir / "model.pt")
    return int(sum(p.numel() for p in model.nets.parameters()))


def table(r: dict) -> str:
    """One row per controller: suite, fault sweep, held-out families, training and the file."""
    lines = ["| controller | suite: goals / collisions / timeouts | fault sweep: goals / collisions | held-out "
             "families: goals / collisions / timeouts | vehicle-steps trained | wall time, s | parameters | "
             "values in the file | step latency, us: the file / as flown |",
             "|---|---|---|---|---:|---:|---:|---:|---:|"]
    for c in r["controllers"].values():
        s, f, h = c["suite"], c["faults"], c["held_out"]
        lines.append(f"| {c['label']} | {s['goals']} / {s['collisions']} / {s['timeouts']} of {s['flights']} | "
                     f"{f['goals']} / {f['collisions']} of {f['flights']} | {h['goals']} / {h['collisions']} / "
                     f"{h['timeouts']} of {h['flights']} | {c['vehicle_steps']:,} | {c['train_s']:.0f} | "
                     f"{c['parameters']:,} | {c['stored_values']:,} | {c['latency_us']['file']:.1f} / "
                     f"{c['latency_us']['flown']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", nargs="?", default=RUN, help=f"a train.py run folder (default {RUN})")
    ap.add_argument("--budgets", type=float, nargs="+", default=[1.0, 10.0],
                    help="PPO's budgets as multiples of the run's closed-loop vehicle-steps (default 1 10)")
    ap.add_argument("--envs", type=int, default=512, help="vehicles flown side by side in training (default 512)")
    ap.add_argument("--worlds", type=int, default=10, help="fresh worlds per held-out family (default 10)")
    ap.add_argument("--repeats", type=int, default=1, help="flights of each fault-sweep level (default 1)")
    ap.add_argument("--seed", type=int, default=0, help="PPO's seed (default 0)")
    ap.add_argument("-o", "--out", default=None, help="output folder (default: a new folder under runs/bench_rl)")
    args = ap.parse_args(argv)
    run = Path(args.run)
    missing = [str(run / f) for f in (*FILES.values(), "result.json", "model.pt") if not (run / f).is_file()]
    if missing:
        ap.error(f"not a train.py run (missing {', '.join(missing)})")
    if args.envs < 1 or args.worlds < 1 or args.repeats < 1 or min(args.budgets) <= 0:
        ap.error("--envs, --worlds, --repeats and --budgets must be positive")
    from fnn_torch.io import new_run_dir
    from fnn_torch.training.closed_loop.flights import trained_families

    t0 = time.perf_counter()
    out = Path(args.out) if args.out else new_run_dir("runs/bench_rl")
    job, sonar, flights, lagged, stage_steps, stage_s = training_setup(run)
    paths = {k: run / f for k, f in FILES.items()}
    rows = {"trained": {"label": f"trained fuzzy (`{paths['trained']}`)", "vehicle_steps": stage_steps,
                        "train_s": stage_s, "parameters": fuzzy_parameters(run)},
            "expert": {"label": f"expert rules (`{paths['expert']}`)", "vehicle_steps": 0, "train_s": 0.0,
                       "parameters": fuzzy_parameters(run)}}
    for budget in args.budgets:
        name = f"ppo_x{budget:g}"
        model, seconds = train_ppo(flights, lagged, job.vehicle, sonar, job.closed_loop.objective,
                                   round(budget * stage_steps), args.seed, args.envs)
        file = export_policy(model, job.vehicle, job.sonar, out / f"{name}.onnx", run=f"bench.rl {name}")
        paths[name] = Path(file["path"])
        rows[name] = {"label": f"PPO, {budget:g}x the stage's vehicle-steps (`{name}.onnx`)",
                      "vehicle_steps": int(model.num_timesteps), "train_s": seconds,
                      "parameters": file["parameters"], "parameters_with_critic": file["parameters_with_critic"],
                      "parity": file["parity"]}
        print(f"{name}: {model.num_timesteps:,} vehicle-steps in {seconds:.0f} s")
    held = [f for f in _families() if f not in trained_families(job.closed_loop)]
    flown = fly_files(paths, args.worlds, args.repeats, held)
    latency = latency_us(paths)
    for k, row in rows.items():
        row |= flown[k] | {"latency_us": latency[k], "stored_values": stored_values(paths[k])}
    payload = {"run": str(run), "ppo": PPO | {"net_arch": NET_ARCH, "envs": args.envs, "seed": args.seed},
               "budgets": args.budgets, "held_out_families": held, "worlds": args.worlds, "repeats": args.repeats,
               "training_flights": len(flights), "controllers": rows}
    report.write(out, "rl", payload, table(payload), t0)
    return payload


def _families() -> list[str]:
    from fnn_torch.sim.families import FAMILIES

    return list(FAMILIES)


if __name__ == "__main__":
    main()
