"""N vehicles of the environments on one batched ``sim.episode.Flight``: actions in, observations, rewards and
``info`` out, and new flights for the vehicles whose flight ended (the vector environment's autoreset)."""

from __future__ import annotations

import numpy as np

from fnn_torch import contract
from fnn_torch.gym.reward import StepObjective
from fnn_torch.gym.spaces import action_bounds, observation_bounds, observe
from fnn_torch.gym.worlds import AUVAvoidSettings, Draws
from fnn_torch.sim.episode import Flight
from fnn_torch.sim.world import World

OUTCOMES = ("flying", "goal", "collision", "timeout")


class Fleet:
    """N vehicles flying the flights ``draws`` gives, one control period per ``step``.

    ``info`` of each vehicle: ``outcome`` (one of ``OUTCOMES``: "flying" until the flight ends), ``clearance_m``
    (the true distance to the nearest obstacle now), ``min_clearance_m`` (the closest approach of the flight,
    swept between samples), ``time_s`` (the flight's time so far), ``position_m`` (x, y, z) and ``scenario``.
    """

    def __init__(self, n: int, s: AUVAvoidSettings, seed: int, draws: Draws | None = None) -> None:
        self.n, self.s = n, s
        self.draws = draws or Draws(s, np.random.default_rng([seed, 0xA0F]))  # the flights' order, from the seed
        scenarios, self.lagged = self.draws.take(n)
        self.flight = Flight(scenarios, s.vehicle, s.sonar, seed=seed, record=False)
        self.obs_low, self.obs_high = observation_bounds(s.vehicle, s.sonar)
        self.act_low, self.act_high = action_bounds(s.vehicle)
        self.objective = StepObjective(s.objective, s.vehicle, n)
        self.objective.restart(np.arange(n), scenarios)
        self.names = np.array([sc.name for sc in scenarios], dtype=object)
        self.previous = self._hold(np.arange(n))  # what a lagged flight flies in its first period
        self.queue, self.queue_lagged, self.queue_env = [], np.zeros(0, dtype=bool), np.zeros(0, dtype=int)
        self.world, self.env = None, np.arange(n)  # the world of the restarts, vehicle i's environment in it
        self.readings = self.flight.readings()

    def observation(self) -> np.ndarray:
        return observe(self.readings, self.obs_low, self.obs_high)

    def step(self, action) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Fly one period under ``action`` (N, 3); (rewards, terminated, truncated, observation) with the next
        period's observation (N, 9). A vehicle whose flight ended stays put until ``restart``."""
        flight = self.flight
        command = np.asarray(action, dtype=np.float64).reshape(self.n, 3)
        if self.s.limits:  # as a controller file bounds its command: the altitude floor and the stop envelope
            r, v = self.readings, self.s.vehicle
            command = contract.limit_command(command, self.act_low, self.act_high, self._lift(), r.sonar,
                                             r.altitude[:, None], v.min_altitude_m, self.s.sonar.range_m,
                                             v.stop(self.s.sonar))
        flown = np.where(self.lagged[:, None], self.previous, command)
        self.previous = command
        active = ~flight.done
        flight.advance(flown)
        rewards = self.objective.reward(flown, active, flight.ends, flight.state.pos)
        ended = active & flight.done
        terminated = ended & (flight.ends.reached | flight.ends.collided)
        self.readings = flight.readings()
        return rewards, terminated, ended & ~terminated, self.observation()

    def info(self) -> dict[str, np.ndarray]:
        """Each vehicle's ``info`` now (the class docstring), one array per key."""
        e = self.flight.ends
        code = np.where(~e.done, 0, np.where(e.reached, 1, np.where(e.collided, 2, 3)))
        return {"outcome": np.array(OUTCOMES, dtype=object)[code], "clearance_m": self.flight.clearance.copy(),
                "min_clearance_m": e.min_swept.copy(), "time_s": e.n_steps * self.s.vehicle.dt_s,
                "position_m": self.flight.state.pos.copy(), "scenario": self.names.copy()}

    def restart(self, which: np.ndarray) -> None:
        """New flights, the next of ``draws``, on the vehicles ``which`` (N,) bool.

        The next flights are drawn ahead, N at a time, and packed into the simulator's world with the flights
        under way, so that a restart only points a vehicle at its new world: packing it again for every
        restart would cost more than the flying."""
        rows = np.flatnonzero(which)
        if not len(rows):
            return
        if len(self.queue) < len(rows):
            self._refill(len(rows))
        k = len(rows)
        scenarios, lagged, at = self.queue[:k], self.queue_lagged[:k], self.queue_env[:k]
        self.queue, self.queue_lagged, self.queue_env = self.queue[k:], self.queue_lagged[k:], self.queue_env[k:]
        self.env[rows] = at
        self.readings = self.flight.restart(which, scenarios, self.world, self.env.copy())
        self.lagged[rows] = lagged
        self.objective.restart(rows, scenarios)
        self.names[rows] = [sc.name for sc in scenarios]
        self.previous[rows] = self._hold(rows)

    def _refill(self, at_least: int) -> None:
        """Draw the next flights (N of them, or ``at_least``) and pack one world of them and those under way."""
        more, lag = self.draws.take(max(self.n, at_least))
        self.queue, self.queue_lagged = [*self.queue, *more], np.concatenate([self.queue_lagged, lag])
        flying = self.flight.scenarios
        self.world = World.from_environments([s.env for s in (*flying, *self.queue)])
        self.env = np.arange(self.n)  # where each flight under way finds its environment in the new world
        self.queue_env = self.n + np.arange(len(self.queue))

    def _hold(self, rows) -> np.ndarray:
        """The command that holds course and speed (0, 0, V) for ``rows``."""
        return np.column_stack([np.zeros((len(rows), 2)), self.flight.state.speed[rows]])

    def _lift(self) -> np.ndarray:
        return np.array([0.0, -self.act_low[1], 0.0])
