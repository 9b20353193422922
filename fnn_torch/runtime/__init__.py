"""The vehicle-side controller: numpy + onnxruntime only (never torch, hydra or matplotlib)."""

from fnn_torch.runtime.controller import CONTRACT, ContractError, ControllerMetadata, OnnxController

__all__ = ["CONTRACT", "ContractError", "ControllerMetadata", "OnnxController"]
