"""Main job: ``python train.py [group=option ...] [key=value ...]`` (Hydra).

Until the fuzzy networks land it flies the reference controllers (straight-to-goal, potential field,
privileged teacher) through the configured scenario and writes metrics and figures into the run directory.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from fnn_torch.config import build, register

register()


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    from hydra.core.hydra_config import HydraConfig

    from fnn_torch.sim.demo import fly_baselines

    vehicle, sonar, scenarios = build(cfg)
    out = HydraConfig.get().runtime.output_dir
    summary = fly_baselines(scenarios, out, vehicle, sonar, seed=cfg.seed, plots=cfg.plots)
    for name, s in summary.items():
        print(f"{name:>9}: success {s['success_rate']:.0%}  collision {s['collision_rate']:.0%}")
    print(f"wrote {out}")
    return summary["teacher"]["success_rate"]


if __name__ == "__main__":
    main()
