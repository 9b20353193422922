"""Checkpoints of the three-network controller: state dict + the config that rebuilds it (weights_only)."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import torch

from fnn_torch import contract
from fnn_torch.io import atomic_write_bytes
from fnn_torch.models.auv import LEGACY_TIE_BOUND, AUVController, AUVNetConfig
from fnn_torch.rules import parse_rule_bases
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams

FORMAT = "fnn_torch.checkpoint/1"


def model_spec(vehicle: VehicleParams, sonar: SonarConfig, net: AUVNetConfig, rule_base_spec: dict) -> dict:
    """Plain data (JSON-able) that rebuilds the model's structure."""
    return {"vehicle": dataclasses.asdict(vehicle), "sonar": dataclasses.asdict(sonar),
            "net": {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(net).items()},
            "rule_base": rule_base_spec}


def build_model(spec: dict) -> AUVController:
    """The (untrained, expert) controller a ``model_spec`` describes."""
    net = AUVNetConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in _net(spec["net"]).items()})
    rule_bases = parse_rule_bases(spec["rule_base"], ("heading", "pitch", "speed"))
    return AUVController(rule_bases, VehicleParams(**_vehicle(spec["vehicle"])), SonarConfig(**spec["sonar"]), net)


def _net(fields: dict) -> dict:
    """A checkpoint's networks as they were trained: one written before ``tie_bound`` bound the heading alone on
    its mirror-equivariant evasion."""
    return fields if "tie_bound" in fields else {**fields, "tie_bound": LEGACY_TIE_BOUND}


def _vehicle(fields: dict) -> dict:
    """A checkpoint's vehicle as it was trained: one written before the stop envelope had none, one with
    the envelope but without its rule read S3 alone, and one without the path's height read S4 and S5 within
    its width."""
    if "stop_envelope" not in fields:
        return {**fields, "stop_envelope": False}
    if "stop_beams" not in fields:
        fields = {**fields, **contract.LEGACY_STOP_RULE}
    if "stop_height_m" not in fields:
        fields = {**fields, "stop_height_m": fields.get("stop_width_m", 2.0)}
    return fields


def save_checkpoint(path: str | Path, model: AUVController, spec: dict, extra: dict | None = None) -> Path:
    """Write {format, spec, state_dict, extra} atomically."""
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "spec": spec, "state_dict": model.state_dict(), "extra": extra or {}}, buf)
    return atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | Path) -> tuple[AUVController, dict]:
    """Rebuild the model from a checkpoint (``torch.load(weights_only=True)``); returns (model, payload)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for truncated / foreign files
        raise ValueError(f"{path} is not a readable fnn_torch checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not an fnn_torch checkpoint (format {FORMAT!r} expected)")
    model = build_model(payload["spec"])
    model.load_state_dict(payload["state_dict"])
    return model.eval(), payload
