"""Seeded typical situations flown by the privileged teacher; every visited state becomes a labelled sample.

Kinds of world (each seeded and randomised): open water, an obstacle ahead, front-left or front-right,
a wall, a corner, a wall with a gap, obstacles above / below / ahead in the vertical plane, a seabed ridge.
Many vehicles start in each world with random offsets, headings and speeds, so the samples cover
varied speeds and target angles. The executed command is the teacher's plus exploration noise (so the
data also holds states a little off the teacher's own path), while the label is always the teacher's
command for the state (DART, Laskey et al. 2017). ``label_rollouts`` also serves DAgger (Ross et al.
2011): fly any policy, label what it visits.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fnn_torch import checks
from fnn_torch.progress import Stepped, bar
from fnn_torch.sim.controllers import Teacher
from fnn_torch.sim.episode import reads_altitude, run_episodes
from fnn_torch.sim.scenarios import Disturbance, Scenario
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.typical import KINDS, typical_worlds
from fnn_torch.sim.vehicle import PLANES, VehicleParams


@dataclass(frozen=True)
class TypicalConfig:
    """Generator of typical-environment samples (configs/data/*.yaml)."""

    seed: int = 0
    worlds_per_kind: int = 5  # seeded worlds of each kind in KINDS
    vehicles_per_world: int = 32  # starts per world (random offset, heading, speed)
    episode_time_s: float = 70.0
    explore_prob: float = 0.3  # chance per step that the executed command is perturbed
    explore_deg: float = 5.0  # std of that perturbation (heading and pitch)
    noise_std_m: float = 0.0  # sonar noise in a third of the worlds (robustness to noisy readings)
    dropout_prob: float = 0.0  # sonar dropouts in the same worlds
    kinds: tuple[str, ...] = KINDS
    open_water_fraction: float = 0.25  # keep at most this share of samples with no echo (they dominate rollouts)
    mirror: bool = True  # add the left-right mirror image of every horizontal / free sample (swap S1, S2; -T_H, -H)

    def __post_init__(self) -> None:
        bad = sorted(set(self.kinds) - set(KINDS))
        if bad:
            raise ValueError(f"TypicalConfig.kinds: unknown kind(s) {bad}; expected some of {KINDS}")
        checks.integer(self, "worlds_per_kind", "vehicles_per_world")
        checks.positive(self, "episode_time_s")
        checks.probability(self, "explore_prob")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["kinds"] = list(self.kinds)
        return d


def typical_scenarios(cfg: TypicalConfig) -> list[Scenario]:
    """Every (world, start) pair of the generator, seeded by ``cfg.seed`` (``sim.typical.typical_worlds``)."""
    noisy = Disturbance(noise_std_m=cfg.noise_std_m, dropout_prob=cfg.dropout_prob)
    return typical_worlds(cfg.kinds, cfg.worlds_per_kind, cfg.vehicles_per_world, cfg.episode_time_s,
                          np.random.default_rng(cfg.seed), noisy)


class _Labeller:
    """Flies ``policy`` (or the teacher when None, plus exploration noise) and records the teacher's labels."""

    def __init__(self, teacher: Teacher, policy, max_steps: int, n: int, rng, explore_prob, explore_deg):
        self.teacher, self.policy = teacher, policy
        self.labels = np.full((max_steps, n, 3), np.nan)
        self.t = 0
        self.rng, self.explore_prob, self.explore_deg = rng, explore_prob, explore_deg

    def reset(self, ctx) -> None:
        self.teacher.reset(ctx)
        if hasattr(self.policy, "reset"):
            self.policy.reset(ctx)

    def observe(self, state, t_s) -> None:
        self.teacher.observe(state, t_s)

    @property
    def reads_altitude(self) -> bool:
        return reads_altitude(self.policy)

    def __call__(self, sonar, target_angle, speed, *altitude):
        label = self.teacher(sonar, target_angle, speed)
        self.labels[self.t] = label
        self.t += 1
        if self.policy is not None:
            return self.policy(sonar, target_angle, speed, *altitude)
        cmd = label.copy()
        kick = self.rng.random(len(cmd)) < self.explore_prob
        cmd[kick, :2] += self.rng.normal(0.0, self.explore_deg, (int(kick.sum()), 2))
        return cmd


def label_rollouts(scenarios, vehicle: VehicleParams, sonar: SonarConfig, seed: int = 0, policy=None,
                   explore_prob: float = 0.0, explore_deg: float = 0.0) -> dict[str, np.ndarray]:
    """Fly ``policy`` (the teacher itself when None) and label every visited state with the teacher.

    Returns arrays over samples: ``sonar`` (S, 5) m, ``target_angle`` (S, 2) deg, ``speed`` (S, 1) m/s,
    ``command`` (S, 3) the teacher's (H deg, P deg, V m/s), ``episode`` (S,) the scenario index and
    ``plane`` (S,) its plane of motion (index into ``PLANES``).
    """
    max_steps = int(np.ceil(max(s.max_time_s for s in scenarios) / vehicle.dt_s))
    lab = _Labeller(Teacher(vehicle, sonar), policy, max_steps, len(scenarios), np.random.default_rng(seed + 1),
                    explore_prob, explore_deg)
    with bar(max_steps, f"data: {len(scenarios)} rollouts", unit="period") as progress:
        batch = run_episodes(scenarios, Stepped(lab, progress), vehicle, sonar, seed=seed)
    alive = np.arange(len(batch.sonar))[:, None] < batch.n_steps[None, :]  # (T, N)
    return {
        "sonar": batch.sonar[alive],
        "target_angle": batch.target_angle[alive],
        "speed": batch.speed[:-1][alive][:, None],
        "command": lab.labels[: len(batch.sonar)][alive],
        "episode": np.broadcast_to(np.arange(len(scenarios)), alive.shape)[alive],
        "plane": np.broadcast_to(np.array([PLANES.index(s.plane) for s in scenarios]), alive.shape)[alive],
    }


def generate(cfg: TypicalConfig, vehicle: VehicleParams | None = None,
             sonar: SonarConfig | None = None) -> dict[str, np.ndarray]:
    """All samples of the generator (see ``label_rollouts`` for the arrays)."""
    vehicle, sonar = vehicle or VehicleParams(), sonar or SonarConfig()
    samples = label_rollouts(typical_scenarios(cfg), vehicle, sonar, seed=cfg.seed,
                             explore_prob=cfg.explore_prob, explore_deg=cfg.explore_deg)
    samples = balance(samples, sonar.range_m, cfg.open_water_fraction, np.random.default_rng(cfg.seed + 2))
    return mirrored(samples) if cfg.mirror else samples


def mirrored(samples: dict) -> dict:
    """The samples plus the left-right mirror image of those not in the vertical plane.

    Mirroring the world across the track swaps S1 and S2 and negates T_H and H; S3..S5, T_V, P and V stay.
    A mirror image keeps its rollout's episode number, so a validation split holds out both halves
    together (a mirrored twin in training would leak into the validation loss).
    """
    flip = samples["plane"] != PLANES.index("vertical")
    m = {k: v[flip].copy() for k, v in samples.items()}
    m["sonar"][:, [0, 1]] = m["sonar"][:, [1, 0]]
    m["target_angle"][:, 0] *= -1.0
    m["command"][:, 0] *= -1.0
    return {k: np.concatenate([samples[k], m[k]]) for k in samples}


def balance(samples: dict, range_m: float, open_fraction: float, rng) -> dict:
    """Drop samples with no echo at random until they are at most ``open_fraction`` of the total."""
    open_water = (samples["sonar"] >= range_m).all(axis=1)
    n_open, n_echo = int(open_water.sum()), int((~open_water).sum())
    keep_open = min(n_open, int(open_fraction / max(1e-9, 1 - open_fraction) * n_echo))
    chosen = rng.choice(np.flatnonzero(open_water), size=keep_open, replace=False)
    keep = np.sort(np.concatenate([np.flatnonzero(~open_water), chosen]))
    return {k: v[keep] for k, v in samples.items()}
