"""Closed-loop training: the three networks' c, sigma and w optimised on flights, not on labels.

Imitation fits a teacher that sees what the sonars cannot, so a better fit can fly worse. Here every
candidate parameter vector is flown, exactly as it ships (the compact graph's math, ``export.reference``,
behind the ``SonarHold``), in freshly generated typical worlds with faults drawn per flight, and scored by
``Objective``. Two methods:

- ``cmaes``: CMA-ES (Hansen 2016; the ``cma`` package, diagonal covariance for ~700 parameters) over the
  parameter vector, each generation's population flown as one batched simulator run;
- ``filtered``: reward-filtered imitation: fly perturbed controllers, keep in every world the best flight
  that did not collide, and refit the networks to its commands with a few Adam epochs of ``fit``, iterate.

The vector is the deviation from the start (expert or imitation) in fixed scales per parameter kind, so one
step size fits all: centres in u (distances) or degrees (angles), widths as log sigma, consequents in
degrees or m/s. The monotone speed network stays monotone: its consequent grid is projected onto the
monotone grids, and an input's MFs that break the likelihood-ratio order are put back to the start's.
"""

from fnn_torch.training.closed_loop.config import METHODS, ClosedLoopConfig, FlightFaults
from fnn_torch.training.closed_loop.flights import (
    CommonFaults,
    Lagged,
    flies_better,
    fly,
    fly_controller,
    submit_validation,
    training_flights,
    validation_flights,
    validation_score,
    validation_scores,
    with_drawn_faults,
)
from fnn_torch.training.closed_loop.objective import Objective, flight_scores
from fnn_torch.training.closed_loop.stage import STATE, train_closed_loop
from fnn_torch.training.closed_loop.vector import ParameterVector

__all__ = [
    "METHODS",
    "STATE",
    "ClosedLoopConfig",
    "CommonFaults",
    "FlightFaults",
    "Lagged",
    "Objective",
    "ParameterVector",
    "flies_better",
    "flight_scores",
    "fly",
    "fly_controller",
    "submit_validation",
    "train_closed_loop",
    "training_flights",
    "validation_flights",
    "validation_score",
    "validation_scores",
    "with_drawn_faults",
]
