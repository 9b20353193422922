"""Typical-environment samples labelled by the privileged teacher, stored with a manifest under data/."""

from fnn_torch.data.store import Dataset, load_or_generate
from fnn_torch.data.typical import TypicalConfig, generate, label_rollouts, typical_scenarios

__all__ = ["Dataset", "TypicalConfig", "generate", "label_rollouts", "load_or_generate", "typical_scenarios"]
