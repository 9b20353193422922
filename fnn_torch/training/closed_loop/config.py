"""Settings of the closed-loop stage (configs/closed_loop/*.yaml) and of the faults drawn per flight."""

from __future__ import annotations

from dataclasses import dataclass, field

from fnn_torch import checks
from fnn_torch.training.closed_loop.objective import Objective

METHODS = ("cmaes", "filtered", "none")


@dataclass(frozen=True)
class FlightFaults:
    """Disturbances drawn per training flight: each kind is present with probability ``prob``, at a level
    uniform up to its maximum."""

    prob: float = 0.5
    noise_max_m: float = 2.0
    dropout_max: float = 0.3
    spurious_max: float = 0.05
    current_max_mps: float = 0.5  # across the track (head-on in the vertical plane)
    latency_prob: float = 0.25  # one control period of latency
    # the noise also moves the beams without an echo (phantom echoes just inside the range): a harder draw
    # than the simulator's sonar, whose noise moves echoes only (sonar.noise_without_echo)
    noise_without_echo: bool = True

    def __post_init__(self) -> None:
        checks.non_negative(self, "noise_max_m", "current_max_mps")
        checks.probability(self, "prob", "dropout_max", "spurious_max", "latency_prob")
        checks.boolean(self, "noise_without_echo")


@dataclass(frozen=True)
class ClosedLoopConfig:
    """The closed-loop stage (configs/closed_loop/*.yaml)."""

    method: str = "cmaes"  # cmaes | filtered | none
    generations: int = 30  # CMA-ES generations, or filtered-imitation iterations
    popsize: int = 16  # candidates flown per generation
    sigma0: float = 0.5  # initial step, in units of the scales below
    worlds_per_kind: int = 2  # fresh typical worlds of each kind per generation
    clutter_per_generation: int = 2  # fresh seeded clutter fields (the suite's kind of world, other seeds)
    passages_per_generation: int = 2  # fresh narrowing corridors and walls with a gap, at random exits and widths
    traps_per_generation: int = 0  # fresh passages closed at their far end (dead ends, U-traps), of random size
    climbs_per_generation: int = 1  # fresh tall obstacles on the track in the vertical plane, to climb over
    # any other world family of sim.families -> fresh worlds of it per generation (and val_worlds_per_kind of it in
    # validation), e.g. {overhang: 1}; configs/closed_loop/cmaes.yaml lists every one at 0
    families: dict[str, int] = field(default_factory=dict)
    # families left out of training and validation altogether: a typical kind, clutter, passage, trap, climb or one
    # of ``families`` (the leave-one-family-out runs of bench.generalise)
    hold_out: tuple[str, ...] = ()
    # worlds of earlier generations where the estimate or its candidates failed, flown again (``replay``)
    replay_per_generation: int = 4
    replay_times: int = 3  # a replayed world is flown again at most this many times
    episode_time_s: float = 160.0
    anchor: float = 0.02  # pull towards the start: anchor * mean squared scaled deviation, off the score
    # nothing in range, every candidate pursues the goal exactly as the stage's ``reference`` does (the expert
    # rules in the pipeline; the start without one): the target-angle MFs stay the reference's and w is projected
    # (``ParameterVector.pin_open_water``); false: the networks may learn open-water offsets
    exact_open_water: bool = True
    # left-right mirror equivariance of what the search learns (``ParameterVector.tie_mirror``): S1 and S2 share
    # their MFs, a rule and its mirror image move together (H negated); the start's tie-breaks stay
    mirror: bool = False
    # the same up-down for the pitch (and speed) network: S4 and S5 share their MFs, T_V's labels mirror (P negated)
    mirror_vertical: bool = False
    # selection that cannot lose a competence: an estimate is kept only if, in every kind of validation world,
    # it collides no more often than the start and reaches no fewer goals beyond the noise (stage.family_losses)
    per_family: bool = True
    # a penalty instead of the construction: pursuit * the largest |command - the reference's command| (in units
    # of the limits) with every sonar at D, off the score (0: off; with exact_open_water it is always 0)
    pursuit: float = 0.0
    val_every: int = 5  # generations between validation flights of the current estimate
    val_draws: int = 3  # the validation flights as they are, then val_draws - 1 times with faults as in training
    val_repeats: int = 1  # the given validation scenarios flown this many times as they are (own noise draws each)
    val_worlds_per_kind: int = 4  # held-out worlds of every training kind added to the validation set (0: none)
    # ... and of every other registered family not held out, trained on or not (false: of the trained ones only):
    # selection then sees a competence the start has in any kind of world
    val_every_family: bool = False
    # safety first, beyond collisions: an estimate is kept only if this percentile of its closest approaches on
    # the validation flights is not below the start's (0: off)
    safety_percentile: float = 0.0
    average_last: int = 0  # > 1: the mean of the last this many safe validated estimates is a candidate too
    refit_epochs: int = 5  # filtered: epochs of fit per iteration
    background: bool = True  # fly the validation flights in a second process, beside the generations
    scale_c_distance: float = 0.1  # u units (1 = S_c)
    scale_c_angle_deg: float = 5.0
    scale_log_sigma: float = 0.15
    scale_w_deg: float = 1.0  # heading and pitch consequents
    scale_w_mps: float = 0.25  # speed consequents
    objective: Objective = field(default_factory=Objective)
    faults: FlightFaults = field(default_factory=FlightFaults)
    seed: int = 0

    def __post_init__(self) -> None:
        checks.one_of(self, "method", METHODS)
        checks.integer(self, "generations", "worlds_per_kind", "val_every", "val_draws", "val_repeats", "refit_epochs")
        checks.integer(self, "popsize", low=2)
        checks.integer(self, "replay_times", low=1)
        checks.integer(self, "clutter_per_generation", "passages_per_generation", "traps_per_generation",
                       "climbs_per_generation", "replay_per_generation",
                       "val_worlds_per_kind",
                       "average_last", low=0)
        checks.positive(self, "sigma0", "episode_time_s", "scale_c_distance", "scale_c_angle_deg", "scale_log_sigma",
                        "scale_w_deg", "scale_w_mps")
        checks.non_negative(self, "anchor", "pursuit")
        _check_families(self.families, self.hold_out)
        checks.boolean(self, "background", "val_every_family")
        if not 0 <= self.safety_percentile < 100:
            raise ValueError(f"ClosedLoopConfig.safety_percentile must be in [0, 100), got {self.safety_percentile!r}")


def _check_families(families: dict, hold_out) -> None:
    from fnn_torch.sim.families import FAMILIES, TRAINING

    unknown = sorted(set(families) - set(FAMILIES)) + sorted(set(hold_out) - set(FAMILIES))
    if unknown:
        raise ValueError(f"ClosedLoopConfig: unknown world families {unknown}; the families are {sorted(FAMILIES)}")
    own = sorted(set(families) & set(TRAINING))
    if own:
        raise ValueError(f"ClosedLoopConfig.families: {own} have counts of their own (worlds_per_kind, "
                         f"clutter_/passages_/traps_/climbs_per_generation); set those instead")
    bad = {k: v for k, v in families.items() if isinstance(v, bool) or not isinstance(v, int) or v < 0}
    if bad:
        raise ValueError(f"ClosedLoopConfig.families: counts must be integers >= 0, got {bad}")
