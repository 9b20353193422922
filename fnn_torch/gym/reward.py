"""The reward: the closed-loop objective (``training.closed_loop.Objective``) paid out period by period.

The objective scores a whole flight (``flight_scores``); its per-step form pays, after every control period
t, the change of the objective of the flight as if it ended there, J_t - J_{t-1} with J_0 = 0, so that the
rewards of a flight sum to its objective J exactly (to float rounding). J_t's terms, with their weights:

=============  ==========================================================  ==============================
term           J_t's value (weight x)                                      paid when
=============  ==========================================================  ==============================
goal           + goal x reached                                            the period the goal is reached
collision      - collision x collided                                      the period of the collision
time           - time x min(1, t dt / time limit)                          every period, time x dt / limit
clearance      - clearance x clip((margin_m - closest approach) / margin_m,  each period that comes closer
               0, 1), the closest approach since the start (m)             than ever within the margin
effort         - effort x mean over the periods of (|H| / H_max + |P| /     every period, as the mean moves
               P_max) / 2, each clipped to 1: the command flown
progress       - progress x (distance to the goal / distance at the start,  every period, as the vehicle
               clipped to 1; 0 once reached)                               nears (+) or leaves (-) the goal
=============  ==========================================================  ==============================

The first period's reward also pays the terms of the start (the distance still to go, a start within the
margin). The defaults are ``Objective()``'s (goal 1, collision 10, time 0.5, clearance 2 within 8 m, effort
0.05, progress 1), which ``python train.py``'s closed-loop stage maximises.
"""

from __future__ import annotations

import numpy as np

from fnn_torch.sim.vehicle import VehicleParams


def default_objective():
    """``Objective()``: imported here, as the training package that holds it imports torch."""
    from fnn_torch.training.closed_loop.objective import Objective

    return Objective()


class StepObjective:
    """Per-vehicle running terms of ``Objective`` over N flights; ``reward`` after each period."""

    def __init__(self, objective, vehicle: VehicleParams, n: int) -> None:
        self.o, self.dt_s = objective, vehicle.dt_s
        self.lim = np.array([vehicle.max_heading_change_deg, vehicle.max_pitch_change_deg])
        self.effort = np.zeros(n)  # the sum of each flight's per-period effort
        self.paid = np.zeros(n)  # J_{t-1}: what the flight has been paid so far
        self.limit_s = np.ones(n)
        self.start, self.goal = np.zeros((n, 3)), np.zeros((n, 3))

    def restart(self, rows, scenarios) -> None:
        """New flights on ``rows``, one scenario each."""
        self.effort[rows] = self.paid[rows] = 0.0
        self.limit_s[rows] = [s.max_time_s for s in scenarios]
        self.start[rows] = [s.start for s in scenarios]
        self.goal[rows] = [s.goal for s in scenarios]

    def reward(self, flown, active, ends, pos) -> np.ndarray:
        """J_t - J_{t-1} (N,) after a period in which the ``active`` vehicles flew the command ``flown`` (N, 3);
        ``ends`` is the flight's ``_Ends`` (reached, collided, periods flown, closest approach), ``pos`` (N, 3)
        m where each vehicle is now. An inactive vehicle is paid 0."""
        o = self.o
        e = np.clip(np.abs(np.nan_to_num(flown[:, :2])) / self.lim, 0.0, 1.0).mean(axis=1)
        self.effort += np.where(active, e, 0.0)
        n = ends.n_steps
        t_frac = np.clip(n * self.dt_s / self.limit_s, 0.0, 1.0)
        close = np.clip((o.margin_m - ends.min_swept) / o.margin_m, 0.0, 1.0)
        to_go = np.linalg.norm(pos - self.goal, axis=1) / np.maximum(np.linalg.norm(self.start - self.goal, axis=1),
                                                                     1e-9)
        left = np.where(ends.reached, 0.0, np.clip(to_go, 0.0, 1.0))
        score = (o.goal * ends.reached - o.collision * ends.collided - o.time * t_frac - o.clearance * close
                 - o.effort * self.effort / np.maximum(n, 1) - o.progress * left)
        reward = np.where(active, score - self.paid, 0.0)
        self.paid = np.where(active, score, self.paid)
        return reward
