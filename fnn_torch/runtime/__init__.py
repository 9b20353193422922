"""The vehicle-side controller: numpy + onnxruntime only (never torch, hydra or matplotlib)."""

from fnn_torch.runtime.controller import CONTRACTS, ContractError, ControllerMetadata, OnnxController
from fnn_torch.runtime.drift import DriftCorrection
from fnn_torch.runtime.escape import TrapEscape
from fnn_torch.runtime.hold import HeldController, SonarHold
from fnn_torch.runtime.stack import flown
from fnn_torch.track import Track  # the simulator's own guidance: T_H, T_V from a program's waypoints

__all__ = ["CONTRACTS", "ContractError", "ControllerMetadata", "DriftCorrection", "HeldController", "OnnxController",
           "SonarHold", "Track", "TrapEscape", "flown"]
