"""Training of fuzzy neural networks: fit() with eta_w / eta_c / eta_sigma groups (eq. 9-12), Jang's hybrid rule."""

from fnn_torch.training.fit import FitConfig, FitResult, fit

__all__ = ["FitConfig", "FitResult", "fit"]
