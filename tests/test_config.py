"""Hydra configs: every option of every group composes and builds a job; typos and wrong types fail at compose time."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from fnn_torch.config import DataSchema, NetSchema, OptimSchema, SonarSchema, VehicleSchema, build_job, register
from fnn_torch.data.typical import TypicalConfig
from fnn_torch.models.auv import AUVNetConfig
from fnn_torch.rules import RuleError
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.training.checkpoint import build_model, model_spec
from fnn_torch.training.fit import FitConfig
from fnn_torch.training.pipeline import TrainJob

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
GROUPS = ("vehicle", "sonar", "net", "rule_base", "optim", "closed_loop", "data", "scenario", "guidance", "experiment",
          "sweep")
OPTIONS = [(g, p.stem) for g in GROUPS for p in sorted((CONFIGS / g).glob("*.yaml"))]

register()


def make_cfg(overrides=(), hydra_cfg: bool = False):
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
            return compose(config_name="train", overrides=list(overrides), return_hydra_config=hydra_cfg)
    finally:
        GlobalHydra.instance().clear()


def test_every_group_folder_is_covered():
    folders = {p.name for p in CONFIGS.iterdir() if p.is_dir()} - {"hydra"}
    assert folders == set(GROUPS)
    assert len(OPTIONS) >= 25


@pytest.mark.parametrize(("group", "option"), OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_every_option_composes_and_builds(group, option):
    cfg = make_cfg([f"{group}={option}"])
    job = build_job(cfg)  # every value through the library's own dataclass checks
    assert isinstance(job, TrainJob)
    if group == "scenario":
        assert len(job.eval_scenarios) >= 1
    if group == "guidance":
        assert job.guidance.name == option
    if group in ("rule_base", "net", "vehicle", "sonar"):
        model = build_model(model_spec(job.vehicle, job.sonar, job.net, job.rule_base))  # parses the rules
        assert model.nets["heading"].n_rules == 189 and model.nets["speed"].n_rules == 243


def test_the_papers_online_form_composes():
    """``optim=gd optim.batch_size=1``: the paper's per-sample updates (k is the sample index, eq. 10-12)."""
    job = build_job(make_cfg(["optim=gd", "optim.batch_size=1"]))
    assert (job.optim.method, job.optim.batch_size) == ("gd", 1)


def test_defaults_build_the_job_of_the_yaml_files():
    """The default job is the YAML files' values (read here, so tuning a default does not break the test)."""
    import yaml

    def option(group, name):
        return yaml.safe_load((CONFIGS / group / f"{name}.yaml").read_text())

    job = build_job(make_cfg())
    assert job.networks == ("heading", "pitch", "speed")
    assert dataclasses.asdict(job.vehicle) == {**option("vehicle", "kinematic"), "dynamics": "kinematic", "hull": None}
    assert dataclasses.asdict(job.sonar) == option("sonar", "default")
    assert dataclasses.asdict(job.optim) == option("optim", "hybrid")
    data = option("data", "typical")
    assert (job.dagger_rounds, job.val_fraction, job.data_root) == (data.pop("dagger_rounds"),
                                                                   data.pop("val_fraction"), data.pop("root"))
    assert job.data == TypicalConfig(**{**data, "kinds": tuple(data["kinds"])})
    net = option("net", "default")
    assert job.net == AUVNetConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in net.items()})
    assert job.rule_base == option("rule_base", "expert")
    assert job.seed == 0 and job.select_closed_loop and job.plots
    assert len(job.eval_scenarios) > 10  # the suite


def test_smoke_experiment_states_only_its_changes():
    job = build_job(make_cfg(["experiment=smoke"]))
    assert job.optim.epochs == 3 and job.optim.method == "hybrid"  # epochs changed, the rest from optim/hybrid
    assert job.data.worlds_per_kind == 1 and job.data.vehicles_per_world == 6 and job.dagger_rounds == 0
    assert not job.select_closed_loop
    assert [s.plane for s in job.eval_scenarios] == ["horizontal"]


def test_hydra_output_dirs_and_sweep_callback():
    hc = make_cfg(hydra_cfg=True).hydra
    assert OmegaConf.to_container(hc, resolve=False)["run"]["dir"].startswith("runs/${now:")
    assert OmegaConf.to_container(hc, resolve=False)["sweep"]["dir"].startswith("runs/multirun/${now:")
    assert hc.job.chdir is False
    assert hc.callbacks.sweep_summary._target_ == "fnn_torch.sweep.SweepSummary"
    assert hc.callbacks.fresh_run_dir._target_ == "fnn_torch.sweep.FreshRunDir"
    sweep = make_cfg(["sweep=optuna"], hydra_cfg=True).hydra.sweeper
    assert sweep.direction == "maximize"  # result.json's objective is the closed-loop validation score
    assert set(sweep.params) == {"optim.ridge", "optim.lr_c", "optim.lr_sigma"}  # what the default hybrid uses


@pytest.mark.parametrize(("schema", "cls"), [
    (VehicleSchema, VehicleParams), (SonarSchema, SonarConfig), (NetSchema, AUVNetConfig), (OptimSchema, FitConfig),
])
def test_schemas_mirror_the_library_dataclasses(schema, cls):
    """Same fields and defaults; the vehicle's ``hull`` (None in the library: Prestero's numbers) is in the
    schema the REMUS 100's own schema, whose defaults are those numbers."""
    from fnn_torch.hull import Remus100

    def fields(c):
        return [(f.name, f.default) for f in dataclasses.fields(c) if f.name != "hull"]

    assert fields(schema) == fields(cls)
    if cls is VehicleParams:
        hull = next(f for f in dataclasses.fields(schema) if f.name == "hull").default_factory()
        assert dataclasses.asdict(hull) == dataclasses.asdict(Remus100())


def test_data_schema_adds_only_the_job_fields():
    names = [f.name for f in dataclasses.fields(DataSchema)]
    assert names == [f.name for f in dataclasses.fields(TypicalConfig)] + ["dagger_rounds", "val_fraction", "root"]


@pytest.mark.parametrize(("override", "match"), [
    ("optim.lr_ww=1", r"lr_ww"),  # a typo in a key
    ("optim.epochs=abc", r"abc.*epochs|epochs.*abc"),  # a wrong type
    ("vehicle.max_speed_mps=fast", r"fast"),
    ("data.mirror=maybe", r"maybe"),
    ("net.order=1.5", r"1.5"),
    ("sedd=1", r"sedd"),
    ("optim=sgd", r"sgd"),  # an option that does not exist
])
def test_typos_and_wrong_types_fail_at_compose_time(override, match):
    with pytest.raises(ConfigCompositionException, match=match):
        make_cfg([override])


def test_forced_new_key_fails_in_build_job():
    cfg = make_cfg(["+optim.lr_ww=1"])  # '+' forces a new key past the schema (Hydra's documented escape hatch)
    with pytest.raises(ValueError, match="lr_ww"):
        build_job(cfg)


@pytest.mark.parametrize(("override", "match"), [
    ("optim.lr_w=0", r"FitConfig\.lr_w must be a finite number > 0, got 0"),
    ("optim.lr_w=-0.1", r"FitConfig\.lr_w must be a finite number > 0"),
    ("optim.lr_sigma=-1", r"FitConfig\.lr_sigma must be"),
    ("optim.method=sgd", r"FitConfig\.method must be one of"),
    ("vehicle.max_speed_mps=-1", r"VehicleParams\.max_speed_mps must be a finite number > 0"),
    ("data.kinds=[open,cave]", r"unknown kind\(s\) \['cave'\]"),
    ("data.val_fraction=1.5", r"TrainJob\.val_fraction must be in \(0, 1\)"),
    ("data.dagger_rounds=-1", r"dagger_rounds must be >= 0"),
    ("networks=[heading,yaw]", r"unknown network\(s\) \['yaw'\]"),
    ("net.distance_sigmas=[0.5,0.4]", r"distance_centres and distance_sigmas need the same number"),
])
def test_bad_values_fail_in_build_job(override, match):
    cfg = make_cfg([override])  # the types are right, so composition succeeds
    with pytest.raises(ValueError, match=match):
        build_job(cfg)


@pytest.mark.parametrize(("overrides", "match"), [
    (["net.distance_centres=[0.3,2.0]", "net.distance_sigmas=[0.5,0.2]"],
     r"input S1 has 3 labels \['I', 'O', 'D'\] but the network config has 2 MFs"),
    (['rule_base.speed.rules=["S3 is X -> FB","always -> FB"]'],
     r"rule base 'rule_base\.speed', rule 1 \('S3 is X -> FB'\): unknown label 'X' for S3"),
    (['rule_base.heading.rules=["S3 is I -> TLL"]'], r"rule_base\.heading.*missing rule\(s\)"),
    (["rule_base.heading.levels.TLL=20"], r"output level TLL = 20.0 lies outside the vehicle's limits"),
])
def test_bad_rule_base_fails_before_any_work(tmp_path, overrides, match):
    cfg = make_cfg(["experiment=smoke", f"data.root={tmp_path / 'data'}", *overrides])
    with pytest.raises(RuleError, match=match):
        build_job(cfg)  # the rule base is parsed with the rest of the config, before any work
    assert not (tmp_path / "data").exists()  # no data generated


def _option_values(group: str, option: str) -> dict:
    """The values an option file sets: its own keys over those of the options its defaults list names."""
    import yaml

    raw = yaml.safe_load((CONFIGS / group / f"{option}.yaml").read_text()) or {}
    values: dict = {}
    for base in raw.pop("defaults", []):
        if base != "_self_":
            values |= _option_values(group, base)
    for key, value in raw.items():
        values[key] = (values.get(key, {}) | value) if isinstance(value, dict) else value
    return values


FIELD = {"vehicle": "vehicle", "sonar": "sonar", "net": "net", "optim": "optim", "closed_loop": "closed_loop"}


@pytest.mark.parametrize(("group", "option"), [o for o in OPTIONS if o[0] in FIELD], ids=lambda x: str(x))
def test_every_value_of_an_option_reaches_the_job(group, option):
    """Not only that an option composes: each value its file sets (through its defaults list too) is the
    value the job's dataclass holds, nested sections included; interpolations (``${seed}``) aside."""
    job = build_job(make_cfg([f"{group}={option}"]))
    got = dataclasses.asdict(getattr(job, FIELD[group]))
    want = _option_values(group, option)
    checked = 0
    for key, value in want.items():
        if isinstance(value, str) and value.startswith("${"):
            continue
        if isinstance(value, dict):
            for sub, v in value.items():
                assert got[key][sub] == pytest.approx(v), f"{group}={option}: {key}.{sub}"
                checked += 1
        else:
            have = list(got[key]) if isinstance(got[key], tuple) else got[key]
            assert have == (pytest.approx(value) if isinstance(value, float) else value), f"{group}={option}: {key}"
            checked += 1
    assert checked >= 3
