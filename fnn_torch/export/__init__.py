"""ONNX export of the three-network controller (contract ``fnn_torch.controller/1``) with a parity check."""

from fnn_torch.export.onnx import CONTRACT, export_controller, export_networks, parity_check

__all__ = ["CONTRACT", "export_controller", "export_networks", "parity_check"]
