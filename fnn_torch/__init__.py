"""fnn_torch: adaptive fuzzy neural network obstacle avoidance for AUVs, trained in PyTorch, flown via ONNX."""

__version__ = "0.1.0"
