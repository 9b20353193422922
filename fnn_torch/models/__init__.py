"""Fuzzy neural networks in torch: the generic FuzzyNeuralNetwork (eq. 8-12) and its layers."""

from fnn_torch.models.fnn import FNNConfig, FuzzyNeuralNetwork

__all__ = ["FNNConfig", "FuzzyNeuralNetwork"]
