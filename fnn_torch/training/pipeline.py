"""The main job: typical-environment data -> the three networks trained (+ DAgger) -> closed-loop evaluation.

Library code, called by ``train.py`` with plain dataclasses; every artifact goes into ``out_dir``:
``metrics.csv`` (per epoch), ``expert.pt`` and ``model.pt`` (checkpoints), ``fit.json``, ``eval/``
(closed-loop metrics and figures), figures of the learning curves (the paper's Fig. 6) and of the
membership functions before and after training, and ``result.json`` (the value a sweeper optimises).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import io
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from fnn_torch.background import Background, offloads
from fnn_torch.data.store import Dataset, load_or_generate
from fnn_torch.data.typical import TypicalConfig, balance, generate, label_rollouts, mirrored, typical_scenarios
from fnn_torch.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from fnn_torch.models.auv import NETWORKS, AUVController, AUVNetConfig, TorchController
from fnn_torch.progress import bar
from fnn_torch.sim.scenarios import Scenario
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import PLANES, VehicleParams
from fnn_torch.track import Guidance
from fnn_torch.training.checkpoint import build_model, model_spec, save_checkpoint
from fnn_torch.training.closed_loop import ClosedLoopConfig, flies_better, submit_validation
from fnn_torch.training.fit import FitConfig, fit

#: which samples teach each network: its channel must be the one that flies in that plane
TRAIN_PLANES = {"heading": ("horizontal", "free"), "pitch": ("vertical", "free"), "speed": PLANES}
#: selection keeps a trained network in place of the expert rules' only when it flies better by more than this
#: many standard errors of the paired difference of the validation flights' scores (``flies_better``)
SELECTION_Z = 2.0


@dataclass(frozen=True)
class TrainJob:
    """Everything the main job needs, as library objects."""

    rule_base: dict  # the rule-base mapping (configs/rule_base/*.yaml): network -> rules
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    sonar: SonarConfig = field(default_factory=SonarConfig)
    net: AUVNetConfig = field(default_factory=AUVNetConfig)
    optim: FitConfig = field(default_factory=FitConfig)
    data: TypicalConfig = field(default_factory=TypicalConfig)
    dagger_rounds: int = 0  # fly the trained controller in new typical worlds, label with the teacher, retrain
    select_closed_loop: bool = True  # keep the earliest round (expert first) no later one beats on validation_set()
    closed_loop: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)  # then train on flights (method none: off)
    sonar_hold: int = 2  # the networks fly behind a SonarHold of this many periods (0 = raw readings)
    networks: tuple[str, ...] = ("heading", "pitch", "speed")  # which networks to train (others stay expert)
    eval_scenarios: tuple[Scenario, ...] = ()  # closed-loop evaluation after training (empty: skip)
    guidance: Guidance = field(default_factory=Guidance)  # how the evaluation's flights get their target angles
    trap_escape: bool = True  # the evaluation flies the controllers behind runtime.TrapEscape
    val_fraction: float = 0.2  # of the rollouts (whole rollouts, so neighbouring samples never straddle)
    seed: int = 0
    plots: bool = True
    data_root: str = "data"

    def __post_init__(self) -> None:
        bad = [n for n in self.networks if n not in NETWORKS]
        if bad or not self.networks:
            raise ValueError(f"TrainJob.networks: unknown network(s) {bad}; expected a non-empty subset of "
                             f"{list(NETWORKS)}")
        if self.dagger_rounds < 0:
            raise ValueError(f"TrainJob.dagger_rounds must be >= 0, got {self.dagger_rounds}")
        if int(self.sonar_hold) != self.sonar_hold or self.sonar_hold < 0:
            raise ValueError(f"TrainJob.sonar_hold must be an integer >= 0 (control periods), got {self.sonar_hold}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"TrainJob.val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.closed_loop.method != "none" and self.net.order != 0:
            raise ValueError(f"TrainJob: the closed-loop stage flies the compact graph of zero-order networks; with "
                             f"net.order={self.net.order} set closed_loop=none")

    @property
    def validation(self) -> list[Scenario]:
        """The scenarios of closed-loop selection and scoring: ``scenarios.validation_set()``, not in the suite."""
        from fnn_torch.sim.scenarios import validation_set

        return validation_set()


def _tensor(a) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float32))


def split_by_episode(ds: Dataset, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, val) over samples, holding out whole rollouts."""
    episodes = np.unique(ds.episode)
    rng = np.random.default_rng(seed)
    n_val = max(1, round(val_fraction * len(episodes)))
    val_eps = rng.choice(episodes, size=n_val, replace=False)
    val = np.isin(ds.episode, val_eps)
    if val.all() or not val.any():
        raise ValueError(f"dataset has {len(episodes)} rollout(s): too few to hold out a validation set")
    return ~val, val


@dataclass
class _Run:
    """One run's fixed parts (job, folder, log, model spec, the expert) and what it has made so far: the
    per-epoch rows, each round's fit results, and the candidate networks (the expert, then each round)."""

    job: TrainJob
    out: Path
    log: object
    spec: dict
    model: AUVController
    expert: AUVController
    background: Background  # a second core for flights that can fly meanwhile
    rows: list = field(default_factory=list)
    rounds: list = field(default_factory=list)
    candidates: list = field(default_factory=list)

    def save_progress(self) -> None:
        _save_progress(self.out, self.model, self.rows, self.rounds, self.candidates)

    def imitate(self, ds: Dataset) -> Dataset:
        """Round 0 on ``ds``, then each DAgger round on ``ds`` plus what the last round's controller visited;
        rounds finished before an interruption are skipped. Returns the aggregate dataset."""
        job = self.job
        for k in range(job.dagger_rounds + 1):
            if k > 0:  # DAgger: the controller as it was after round k - 1 flies new worlds (rebuilt on resume)
                visited = self._visited(k)
                ds = ds.concat(Dataset.from_arrays(visited))
                self.log(f"dagger round {k}: {len(visited['sonar'])} states visited by the trained controller, "
                         f"{len(ds)} in all")
            if len(self.candidates) > k + 1:
                continue  # round k finished before an interruption
            if len(self.rounds) <= k:
                self.rounds.append({})
            self.train_networks(ds, k)
            self.candidates.append((f"round {k}", copy.deepcopy(self.model.state_dict())))
            self.save_progress()
        return ds

    def _visited(self, k: int) -> dict:
        """The states the controller of round k - 1 visits in new worlds, labelled by the teacher."""
        job = self.job
        flown = copy.deepcopy(self.model)
        flown.load_state_dict(self.candidates[k][1])
        worlds = typical_scenarios(dataclasses.replace(job.data, seed=job.data.seed + 1000 * k))
        visited = label_rollouts(worlds, job.vehicle, job.sonar, seed=job.seed + 1000 * k,
                                 policy=held(job, TorchController(flown)))
        visited = balance(visited, job.sonar.range_m, job.data.open_water_fraction, np.random.default_rng(job.seed + k))
        return mirrored(visited) if job.data.mirror else visited

    def train_networks(self, ds: Dataset, round_: int) -> dict:
        """One round of ``fit`` for each network in ``job.networks`` not yet in this round's results (resume);
        the progress is saved after each network."""
        job, results = self.job, self.rounds[round_]
        train_mask, val_mask = split_by_episode(ds, job.val_fraction, job.seed + round_)
        feats = self.model.features(_tensor(ds.sonar), _tensor(ds.target_angle), _tensor(ds.speed))
        for name in job.networks:
            if name in results:
                continue  # done before an interruption: its weights are already in the model
            planes = np.isin(ds.plane, [PLANES.index(p) for p in TRAIN_PLANES[name]])
            tr, va = train_mask & planes, val_mask & planes
            if not tr.any() or not va.any():
                raise ValueError(f"no training or validation samples for the {name} network in planes "
                                 f"{TRAIN_PLANES[name]}; generate more data (data.worlds_per_kind)")
            x, y = feats[name], _tensor(ds.command[:, NETWORKS[name][1]])
            results[name] = self._fit_one(name, round_, x[tr], y[tr], x[va], y[va])
            self.save_progress()
        return results

    def _fit_one(self, name: str, round_: int, x, y, x_val, y_val) -> dict:
        """``fit`` the ``name`` network; its epoch rows join ``rows`` once it is done (so a resumed run logs
        each epoch once). A diverged fit leaves the last good model on disk before stopping the run."""
        unit_rows: list = []
        epochs = bar(self.job.optim.epochs, f"round {round_} {name}", unit="epoch")

        def callback(rec):
            unit_rows.append({"round": round_, "network": name, **rec})
            epochs.update(1)
            epochs.set_postfix_str(f"train {rec['train_loss']:.4g} val {rec['val_loss']:.4g}")

        t0 = time.perf_counter()
        try:
            with epochs:
                r = fit(self.model.nets[name], x, y, x_val, y_val, config=self.job.optim, callback=callback)
        except FloatingPointError as err:  # fit has restored the best state; keep it on disk before stopping
            path = save_checkpoint(self.out / "diverged.pt", self.model, self.spec, {"kind": "diverged",
                                                                                    "network": name})
            raise FloatingPointError(f"{err}; the last good model is saved in {path}") from None
        with torch.no_grad():  # the expert rules on this round's validation set: the objective's reference
            expert_loss = float(0.5 * torch.mean((self.expert.nets[name](x_val)[:, 0] - y_val) ** 2))
        done = {"initial_val_loss": r.initial_val_loss, "best_val_loss": r.best_val_loss,
                "expert_val_loss": expert_loss, "best_epoch": r.best_epoch, "epochs": r.epochs_run,
                "seconds": time.perf_counter() - t0, "train_samples": len(x), "val_samples": len(x_val),
                "stop": r.stop_reason}
        self.log(f"round {round_} {name}: val loss {r.initial_val_loss:.4g} -> {r.best_val_loss:.4g} "
                 f"({r.epochs_run} epochs, {done['seconds']:.1f} s)")
        self.rows.extend(unit_rows)
        return done

    def choose(self) -> dict:
        """Selection in closed loop among the candidates, then the closed-loop stage; the model ends as shipped."""
        job = self.job
        selection = (select(self.model, self.candidates, job, self.log, self.background) if job.select_closed_loop
                     else {"networks": dict.fromkeys(NETWORKS, self.candidates[-1][0])})
        if job.closed_loop.method != "none":  # keep what imitation and selection chose, then train on flights
            save_checkpoint(self.out / "imitation.pt", self.model, self.spec,
                            {"kind": "imitation", "selection": dict(selection)})
            closed = _closed_loop_stage(self.model, job, self.out, self.log, self.background, self.expert)
            selection["closed_loop"] = {k: closed[k] for k in ("method", "chosen_generation", "chosen_averaged",
                                                               "vehicle_steps", "seconds")}
            if closed["chosen_generation"] > 0:
                selection["networks"] = dict.fromkeys(NETWORKS, f"closed loop ({job.closed_loop.method})")
        self.log(f"shipping: {selection['networks']}")
        return selection

    def write_training(self, ds: Dataset, data_dir, selection: dict) -> dict:
        """model.pt, metrics.csv, fit.json and the learning figures; returns the fit summary."""
        out, rounds = self.out, self.rounds
        save_checkpoint(out / "model.pt", self.model, self.spec, {"kind": "trained", "rounds": rounds,
                                                                  "selection": selection})
        _write_csv(out / "metrics.csv", self.rows)
        summary = {name: {"expert_val_loss": rounds[-1][name]["expert_val_loss"],
                          "val_loss": rounds[-1][name]["best_val_loss"],
                          "epochs": sum(r[name]["epochs"] for r in rounds),
                          "seconds": sum(r[name]["seconds"] for r in rounds)} for name in self.job.networks}
        atomic_write_json(out / "fit.json", {"rounds": rounds, "summary": summary, "data": str(data_dir),
                                             "samples": len(ds), "selection": selection})
        if self.job.plots:
            from fnn_torch.viz.learning import plot_learning_curves, plot_memberships

            plot_learning_curves(self.rows, out / "learning_curves.png")
            for name in NETWORKS:
                plot_memberships(self.expert.nets[name], self.model.nets[name], NETWORKS[name][0],
                                 out / f"mf_{name}.png",
                                 title=f"{name} network: membership functions before and after training")
        return summary

    def export_and_evaluate(self, overwrite: bool) -> tuple[dict, dict]:
        """controller.onnx and expert.onnx, then both flown through the ONNX path in the evaluation scenarios."""
        from fnn_torch.export.onnx import export_controller
        from fnn_torch.runtime import OnnxController

        job, out = self.job, self.out
        with bar(2, "export", unit="file") as files:
            exported = {}
            for name, m in (("controller", self.model), ("expert", self.expert)):
                exported[name] = export_controller(m, out / f"{name}.onnx", run=run_id(out), overwrite=overwrite,
                                                   hold_periods=job.sonar_hold)
                files.update(1)
        info = exported["controller"]
        self.log(f"exported {info['path']} ({info['compute_nodes']} compute nodes, parity {info['parity']})")
        evaluation = {}
        if job.eval_scenarios:  # through the ONNX path, as another program would fly it
            from fnn_torch.evaluate import evaluate_controllers

            onnx = {kind: evaluated(job, OnnxController.load(out / f"{name}.onnx"))
                    for kind, name in (("trained", "controller"), ("expert", "expert"))}
            evaluation = evaluate_controllers(onnx, list(job.eval_scenarios), out / "eval", job.vehicle, job.sonar,
                                              seed=job.seed, plots=job.plots, guidance=job.guidance,
                                              background=self.background)
        return exported, evaluation


def run(job: TrainJob, out_dir: str | Path, log=print, resume: bool = False) -> dict:
    """The whole main job; returns the result (also written to ``out_dir/result.json``).

    With ``resume``, continues an interrupted run in ``out_dir`` from its ``progress.pt`` (written after
    every network of every round): finished networks are not trained again, and because every step is
    seeded the result equals that of an uninterrupted run.
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    state = _open_run_dir(out, resume)
    torch.manual_seed(job.seed)
    spec = model_spec(job.vehicle, job.sonar, job.net, job.rule_base)
    model = build_model(spec)  # parses the rule bases: a bad rule fails here, before any work
    expert = copy.deepcopy(model)
    if not (out / "expert.pt").exists():
        save_checkpoint(out / "expert.pt", expert, spec, {"kind": "expert"})
    data_spec = {"typical": job.data.to_dict(), "vehicle": dataclasses.asdict(job.vehicle),
                 "sonar": dataclasses.asdict(job.sonar)}
    ds, data_dir = load_or_generate(data_spec, lambda: generate(job.data, job.vehicle, job.sonar), job.data_root, log)

    with Background(enabled=job.closed_loop.background) as background:
        r = _Run(job, out, log, spec, model, expert, background,
                 candidates=[("expert", copy.deepcopy(model.state_dict()))])
        if state:
            r.rows, r.rounds, r.candidates = state["rows"], state["rounds"], state["candidates"]
            model.load_state_dict(state["state_dict"])
            log(f"resuming {out}: {sum(len(x) for x in r.rounds)} network(s) of {len(r.rounds)} round(s) already "
                "trained")
        ds = r.imitate(ds)
        selection = r.choose()
        # the sweeper's objective: the shipped controller's closed-loop score on the validation set (maximise),
        # flown meanwhile
        final = submit_validation([model, expert], job.validation, job.vehicle, job.sonar, job.sonar_hold,
                                  job.closed_loop, background)
        fit_summary = r.write_training(ds, data_dir, selection)
        exported, evaluation = r.export_and_evaluate(overwrite=resume)
        flown, rules = ({k: v for k, v in summary.items() if k != "flight_scores"} for summary in final.result())
    log(f"closed-loop validation score of the shipped controller: {flown['score']:+.3f}, {flown['collisions']} "
        f"collisions in {flown['flights']} flights (expert rules: {rules['score']:+.3f}, {rules['collisions']})")
    imitation = float(np.mean([fit_summary[n]["val_loss"] / fit_summary[n]["expert_val_loss"] for n in job.networks]))
    result = {"objective": flown["score"], "validation": flown, "validation_expert": rules,
              "imitation_loss_ratio": imitation,
              "fit": fit_summary, "eval": evaluation, "export": exported, "selection": selection,
              "seconds": time.perf_counter() - t_start, "samples": len(ds)}
    atomic_write_json(out / "result.json", result)
    return result


def _open_run_dir(out: Path, resume: bool) -> dict | None:
    """Check ``out`` for a new run (nothing of another run's in it) or a resume (unfinished); the saved
    progress of a resumed run, else None. Creates the folder."""
    state = _load_progress(out) if resume else None
    taken = [n for n in ("expert.pt", "model.pt", "result.json", "controller.onnx") if (out / n).exists()]
    if taken and not resume:
        raise FileExistsError(f"{out} already holds another run's {taken}; choose a new run directory "
                              f"(nothing was overwritten), or resume it")
    if resume and (out / "result.json").exists():
        raise FileExistsError(f"{out} has finished (result.json exists): nothing to resume")
    out.mkdir(parents=True, exist_ok=True)
    return state


def select(model: AUVController, candidates: list, job: TrainJob, log=print, background=None) -> dict:
    """Load into ``model`` the state that flies best (the closed-loop objective) on ``job.validation``.

    Imitation loss is not closed-loop skill: a network can fit the teacher better and fly worse. Each
    candidate (the expert rules, then each training round) is flown whole; then, starting from the best,
    each trained network of the last round is swapped in alone and kept if it flies better. "Better" is
    beyond the noise of the draws: the mean paired difference of the flight scores exceeds ``SELECTION_Z``
    of its standard errors (``flies_better``); else the earlier, simpler choice stays. The validation
    scenarios are not in the evaluation suite.

    With ``background`` (an enabled ``fnn_torch.background.Background``) the candidates fly there while this
    process flies the first swaps into every earlier candidate (zero-order networks, at most two earlier
    candidates), the ones the search will try unless a swap is kept first; each is flown alone, as the
    search would fly it, so the scores and the choice are the same.
    """
    scenarios = job.validation
    last_name, last = candidates[-1]
    # the guesses are worth flying while the candidates fly in the child: zero-order networks (side by side
    # there) and few of them
    tried = [(name, net) for name, _ in candidates[:-1] for net in job.networks] if (
        offloads(background) and model.net_config.order == 0 and len(candidates) <= 3) else []
    flights = bar(len(candidates) + len(tried) + len(job.networks), "selection", unit="controller")

    def submit(states, where=None):  # flown side by side
        models = [copy.deepcopy(model) for _ in states]
        for m, state in zip(models, states, strict=True):
            m.load_state_dict(state)
        flights.update(len(states))
        return submit_validation(models, scenarios, job.vehicle, job.sonar, job.sonar_hold, job.closed_loop, where)

    def swapped(state, net):
        return {k: (last[k] if k.startswith(f"nets.{net}.") else v) for k, v in state.items()}

    whole = submit([state for _, state in candidates], background)
    # (candidate, network) -> that swap's flight, each alone as the search flies it (a vehicle's last bits can
    # depend on its row in a batch): the last one asked for first, in the child after the candidates
    there = tried[-1:] if len(tried) > 1 else []
    guesses = {k: submit([swapped(dict(candidates)[k[0]], k[1])], background if k in there else None)
               for k in there + [k for k in tried if k not in there]}
    flown = dict(zip([name for name, _ in candidates], whole.result(), strict=True))
    scores = {name: r["score"] for name, r in flown.items()}
    for name in scores:
        log(f"closed-loop validation, {name}: score {scores[name]:+.3f}")
    best = candidates[0][0]
    for name, _ in candidates[1:]:  # a later candidate wins only beyond the noise of the draws
        if flies_better(flown[name], flown[best], SELECTION_Z):
            best = name
    state, best_flown, parts = copy.deepcopy(dict(candidates)[best]), flown[best], {n: best for n in NETWORKS}
    for net in job.networks:
        if parts[net] == last_name:
            continue
        trial = swapped(state, net)
        guessed = (best, net) in guesses and last_name not in parts.values()  # nothing kept yet: as guessed
        r = (guesses[best, net] if guessed else submit([trial])).result()[0]
        log(f"closed-loop validation, {parts[net]} with the {net} network of {last_name}: {r['score']:+.3f}")
        if flies_better(r, best_flown, SELECTION_Z):
            state, best_flown, parts[net] = trial, r, last_name
    flights.close()
    model.load_state_dict(state)
    log(f"selected: {parts}")
    return {"networks": parts, "score": best_flown["score"], "scores": scores,
            "scenarios": [s.name for s in scenarios]}


def _closed_loop_stage(model: AUVController, job: TrainJob, out: Path, log, background,
                       expert: AUVController) -> dict:
    """Train the selected networks on flights (``closed_loop``), the pursuit term holding them to the
    ``expert`` rules' open-water commands; writes closed_loop.csv and its figure."""
    from fnn_torch.training.closed_loop import train_closed_loop

    t0 = time.perf_counter()
    every = max(1, job.closed_loop.generations // 10)
    generations = bar(job.closed_loop.generations, f"closed loop ({job.closed_loop.method})", unit="gen")

    def progress(row, total) -> None:
        generations.update(row["generation"] - generations.n)
        if row["generation"] % every == 0 or row["generation"] == total:
            log(f"closed loop {row['generation']}/{total}: training score {row['train_estimate']:+.3f} (start "
                f"{row['train_start']:+.3f}), {row['vehicle_steps']:,} vehicle-steps")

    with generations:
        closed = train_closed_loop(model, job.closed_loop, job.vehicle, job.sonar, job.sonar_hold, job.validation,
                                   out, log=log, progress=progress, fit_config=job.optim, networks=job.networks,
                                   background=background, reference=expert)
    closed["seconds"] = time.perf_counter() - t0
    _write_rows(out / "closed_loop.csv", closed["history"])
    _write_rows(out / "closed_loop_validation.csv", closed["validation"])
    if job.plots:
        from fnn_torch.viz.learning import plot_closed_loop

        plot_closed_loop(closed["history"], closed["validation"], out / "closed_loop.png",
                         chosen=closed["chosen_generation"])
    return closed


def _write_rows(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    if rows:  # every row's keys (a stage resumed from an older state has rows without the newer ones)
        w = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in rows for k in r)), restval="")
        w.writeheader()
        w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def run_id(run_dir: str | Path) -> str:
    """A run's name for the ONNX metadata: its path below ``runs/`` (e.g. ``2026-12-16/07-43-47-123456``), or
    the directory's own name; never the training machine's absolute path."""
    parts = Path(run_dir).resolve().parts
    if "runs" in parts:
        i = len(parts) - 1 - parts[::-1].index("runs")
        if i < len(parts) - 1:
            return "/".join(parts[i + 1:])
    return parts[-1]


def held(job: TrainJob, controller):
    """``controller`` behind the job's ``SonarHold``: how the networks fly in selection and evaluation."""
    from fnn_torch.runtime import HeldController, SonarHold

    return HeldController(controller, SonarHold(job.sonar.range_m, job.vehicle.dt_s, job.sonar_hold))


def evaluated(job: TrainJob, controller):
    """An ``OnnxController`` as the evaluation flies it (``runtime.flown``): with the job's sonar hold and, with
    ``trap_escape``, the trap escape (a stateful file, contract 3 to 5, holds both; another flies behind the numpy
    stages), without the velocity over ground, as the networks were trained."""
    from fnn_torch.runtime import flown

    return flown(controller, job.sonar_hold, job.trap_escape)


PROGRESS = "progress.pt"


def _save_progress(out: Path, model, rows, rounds, candidates) -> None:
    buf = io.BytesIO()
    torch.save({"format": "fnn_torch.progress/1", "state_dict": model.state_dict(), "rows": rows, "rounds": rounds,
                "candidates": candidates}, buf)
    atomic_write_bytes(out / PROGRESS, buf.getvalue())


def _load_progress(out: Path) -> dict | None:
    """The saved progress of an interrupted run in ``out`` (None if it stopped before the first network)."""
    if not out.is_dir():
        raise FileNotFoundError(f"nothing to resume: {out} does not exist")
    path = out / PROGRESS
    if not path.is_file():
        return None
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or state.get("format") != "fnn_torch.progress/1":
        raise ValueError(f"{path} is not an fnn_torch progress file")
    return state


def _write_csv(path: Path, rows: list[dict]) -> None:
    keys = ["round", "network", "epoch", "train_loss", "val_loss", "lr_w", "lr_c", "lr_sigma", "seconds"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())
