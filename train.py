"""Main job: ``python train.py [group=option ...] [key=value ...]`` (Hydra; ``-m`` for sweeps).

Generates (or reuses) the typical-environment data, trains the heading, pitch and speed networks by
imitation and then in closed loop, and flies the result through the configured scenarios next to the
baselines. Returns the shipped controller's closed-loop validation score (higher is better) for sweepers.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from fnn_torch.config import build_job, register

register()


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    from hydra.core.hydra_config import HydraConfig

    from fnn_torch.config import resumed_config
    from fnn_torch.training.pipeline import run

    out, resume = HydraConfig.get().runtime.output_dir, bool(cfg.resume)
    if resume:  # python train.py resume=<run dir>: the interrupted run's own config, into its own directory
        out, cfg = cfg.resume, resumed_config(cfg.resume)
    job = build_job(cfg)  # every value and the rule base are checked here, before any work starts
    result = run(job, out, resume=resume)
    for name, s in result["eval"].items():
        print(f"{name:>9}: success {s['success_rate']:.0%}  collision {s['collision_rate']:.0%}")
    print(f"objective {result['objective']:.4f} ({result['seconds']:.0f} s); wrote {out}")
    return result["objective"]


if __name__ == "__main__":
    main()
