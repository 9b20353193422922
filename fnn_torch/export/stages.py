"""The stateful contracts' graph (3 to 5): the sonar hold, the networks and the trap escape in one module, with
state in and out (and for contracts 4 and 5 the drift correction in front, ``contract.correct_target``).

``StatefulGraph(compact, hold, escape)`` computes, per vehicle and period, what the numpy stack
``HeldController(TrapEscape(controller))`` computes (``runtime.hold``, ``runtime.escape``: the reference
implementation, and the runtime of contract 1 and 2 files), from the same readings and the state
(``contract.STATES``: 24 columns, 26 with contract 5's memory) that the previous period answered:

    held, hold state  = the hold of ``sonar`` (each lost echo kept up to ``hold_periods`` periods, at rest
                        ``stopped_periods``, closed by the travel |speed| period; -1 m where nothing is held)
    command           = the compact graph's command for the held sonar (the networks, the floor, the envelope)
    command, escape   = the escape's rules on the held sonar, the target angle, |speed| and that command (with
                        the escape's memory of a lost side echo first, for contract 5: ``STATE``'s last columns)

Every rule is elementwise (Where, comparisons, one ReduceMin for the echo in the way), so the file needs no
loop and no control flow: a vehicle's state moves only its own row. Counts are float32, exact up to 2^24
periods; the streak of echoes stops counting at ``confirm`` (or ``stopped_confirm``, the rest hold's), where it
has done its work.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from fnn_torch import contract
from fnn_torch.runtime.escape import CRUISE, FOLLOW, PERIODS, TrapEscape
from fnn_torch.runtime.hold import SonarHold


class StatefulGraph(nn.Module):
    """forward(sonar, target_angle, speed, altitude, state[, velocity]) -> (command (N, 3), state_out (N, S));
    ``velocity`` (contract 4 and 5, ``drift=True``) corrects the target angles for the drift first; an escape with
    the memory of a lost side echo (``escape.length``, contract 5) carries it in two more columns (S = 26, else 24)."""

    def __init__(self, compact: nn.Module, hold: SonarHold, escape: TrapEscape, drift: bool = False) -> None:
        super().__init__()
        self.drift = bool(drift)
        if escape.range_m != hold.range_m or escape.range_m != compact.range_m:
            raise ValueError(f"StatefulGraph: the hold ({hold.range_m} m), the escape ({escape.range_m} m) and the "
                             f"networks ({compact.range_m} m) must read one sonar range")
        self.compact = compact
        self.range_m, self.period_s = float(hold.range_m), float(hold.period_s)
        self.hold_periods, self.confirm = float(hold.hold_periods), float(hold.confirm)
        self.stopped_periods, self.stopped_mps = float(hold.stopped_periods), float(hold.stopped_mps)
        self.stopped_confirm, self.rests = float(hold.stopped_confirm), hold.rests
        self.max_turn, self.max_speed = escape.max_turn, escape.max_speed
        self.accel, self.margin, self.way = escape.accel, escape.margin, escape.way
        self.settings, self.abeam_range = dict(escape.settings), escape.abeam_range
        self.steerage = escape.steerage
        self.length = escape.length  # None: no close quarters (contracts 3 and 4)
        self.side_within = escape.side_within
        cos, within = contract.stop_beams(*self.way)
        self.register_buffer("path_cos", torch.tensor([cos]))
        self.register_buffer("path_within", torch.tensor([within]))
        # the compact graph's envelope is the escape's cap when both brake, keep the margin and read the way alike
        self.shares_stop = compact.stop is not None and tuple(compact.stop) == (self.accel, self.period_s,
                                                                                self.margin, *self.way)

    def forward(self, sonar, target_angle, speed, altitude, state, velocity=None):
        if self.drift:
            target_angle = contract.correct_target(target_angle, velocity)
        v = torch.where(torch.abs(speed) < math.inf, torch.abs(speed), math.inf)  # NaN and +-inf: inf, never slow
        memory = [] if self.length is None else [2]
        parts = torch.split(state, [5, 5, 5] + [1] * 9 + memory, dim=1)  # one Split node: the state's columns
        held, hold_state = self._hold(sonar, v, *parts[:3])
        command, d, angles, stop = self.compact.run(held, target_angle, speed, altitude)
        t_h = torch.clamp(angles[:, :1], -180.0, 180.0)  # the networks' wrap (beyond 1.3e8 deg, float32's own)
        kept = []
        if memory:
            command, kept = self._close_quarters(d, v, command, parts[12], parts[11])
        command, escape_state = self._escape(d, t_h, v, command, stop, *parts[3:12])
        return command, torch.cat([*hold_state, *escape_state, *kept], dim=1)

    # ---- runtime.SonarHold ---------------------------------------------------------------------------------

    def _hold(self, x, v, last, age, streak):
        invalid = torch.isnan(x)
        silent = x >= self.range_m  # no return; NaN compares False
        held = torch.clamp(last - v * self.period_s, min=0.0)
        rest = (v <= self.stopped_mps) & (streak >= self.stopped_confirm)  # held longer at rest
        hold = (silent | invalid) & (last >= 0.0) & (age < torch.where(rest, self.stopped_periods, self.hold_periods))
        out = torch.where(hold & ~invalid, held, x)  # NaN stays NaN (0 m to the networks)
        echo = ~(silent | invalid)
        count = torch.clamp(streak + 1.0, max=max(self.confirm, self.stopped_confirm) if self.rests else self.confirm)
        kept = torch.where(hold & (v <= self.stopped_mps), streak, 0.0) if self.rests else 0.0  # SonarHold's rule
        streak = torch.where(echo, count, kept)
        confirmed = echo & (streak >= self.confirm)
        last = torch.where(hold, held, torch.where(confirmed, torch.clamp(x, min=0.0), contract.NOTHING_HELD))
        return out, (last, torch.where(hold, age + 1.0, 0.0), streak)

    # ---- runtime.TrapEscape --------------------------------------------------------------------------------

    def _close_quarters(self, d, v, command, memory, on):
        """Contract 5's close quarters, where the escape is on: the memory of a lost side echo
        (``TrapEscape._close_quarters``), then the turn off a side echo in the way (``contract.turn_off_side_echo``)."""
        speed = torch.clamp(v, max=self.max_speed)
        remembered = contract.remember_lost_echo(memory, d, speed, self.max_turn / self.period_s, self.length,
                                                 self.period_s, self.way[1], self.settings["memory_m"])
        remembered = torch.where(on > 0.5, remembered, memory)
        h = contract.keep_off_lost_echo(command[:, :1], remembered, d, self.range_m)
        kept = torch.cat([h, command[:, 1:]], dim=1)
        kept = contract.turn_off_side_echo(kept, d, self.range_m, self.side_within, self.settings["stuck_mps"],
                                           self.max_turn)
        return torch.where(on > 0.5, kept, command), [remembered]

    def _escape(self, d, t_h, v, command, stop, mode, side, turned, hemmed, stuck, lost, circling, can_turn, on):
        """The escape on the clean ranges ``d`` and the wrapped T_H ``t_h`` that the compact graph computed (and
        with the stop envelope its speed ``stop``, the escape's cap: one rule, computed once)."""
        s = self.settings
        ahead = self._ahead(d)  # (N, 1)
        h_cmd, p_cmd, v_cmd = torch.split(command, 1, dim=1)
        d1, d2, d3, d4, d5 = torch.split(d, 1, dim=1)
        # a follower goes back to cruise: nothing in the way and turned back, or the wall long lost
        following = mode == FOLLOW
        clear = ahead >= self.range_m
        wall = torch.where(side > 0.0, d2, d1)
        lost = torch.where(following & clear & (wall >= self.range_m), lost + 1.0, 0.0)
        back = (side * turned <= 0.0) & clear
        mode = torch.where(following & (back | (lost >= s["lost_periods"])), float(CRUISE), mode)
        # a cruiser starts to follow: hemmed in, stopped in front of an echo, or circling
        cruising = mode == CRUISE
        slow = (v_cmd <= s["slow_mps"]) & (v <= s["slow_mps"])
        closed = torch.maximum(torch.maximum(d1, d2), d3) < s["hemmed_m"]
        stopped = (v_cmd <= s["stuck_mps"]) & (v <= s["stuck_mps"]) & (ahead < self.range_m)
        hemmed = torch.where(cruising & slow & closed, hemmed + 1.0, 0.0)
        stuck = torch.where(cruising & stopped, stuck + 1.0, 0.0)
        circling = circling + torch.where(cruising & (torch.abs(h_cmd) < math.inf), h_cmd, 0.0)
        circled = torch.abs(circling) >= 360.0
        start = (((hemmed >= s["hemmed_periods"]) | (stuck >= s["stuck_periods"]) | circled) & (can_turn > 0.5)
                 & (on > 0.5))
        farther = torch.where(d1 >= d2, 1.0, -1.0)
        new_side = torch.where(torch.abs(t_h) > s["tried_deg"], torch.sign(t_h), farther)
        new_side = torch.where(circled, torch.sign(circling), new_side)
        if self.steerage > 0:  # no turn at rest: never towards a side beam's echo nearer than it can stop
            reach = v * self.period_s + v * v / (2.0 * self.accel) + self.margin
            new_side = torch.where(torch.where(new_side > 0.0, d1, d2) < reach, farther, new_side)
        side = torch.where(start, new_side, side)
        turned = torch.where(start, -t_h, turned)
        mode = torch.where(start, float(FOLLOW), mode)
        hemmed, stuck = torch.where(start, 0.0, hemmed), torch.where(start, 0.0, stuck)
        circling = torch.where(start, 0.0, circling)
        # a stopped vehicle that cannot turn creeps past an echo off its nose (TrapEscape._creep)
        abeam = torch.minimum(torch.minimum(d1, d2), torch.minimum(d4, d5)) * math.sin(math.radians(self.way[1]))
        creep = ((can_turn < 0.5) & (on > 0.5) & (mode == CRUISE) & (stuck >= s["stuck_periods"]) & (d3 >= s["front_m"])
                 & (abeam >= s["creep_abeam_m"]))
        v_cmd = torch.where(creep, torch.clamp(v_cmd, min=s["creep_mps"]), v_cmd)
        # a follower keeps the wall on its side (TrapEscape._follow)
        following = mode == FOLLOW
        wall = torch.where(side > 0.0, d2, d1)
        h = torch.clamp(side * s["gain"] * (self.abeam_range - wall), -self.max_turn, self.max_turn)
        h = torch.where(wall >= self.range_m, -0.5 * self.max_turn * side, h)
        blocked = ahead < s["front_m"]
        h = torch.where(blocked, self.max_turn * side, h)
        if self.steerage > 0:  # no steerage way: it gains way before it turns
            h = torch.where(v < self.steerage, 0.0, h)
        if not self.shares_stop:
            stop = contract.stop_speed(ahead, self.accel, self.period_s, self.margin)
        cap = torch.clamp(torch.minimum(stop, torch.where(blocked, s["turn_mps"], s["follow_mps"])), 0.0,
                          self.max_speed)
        command = torch.cat([torch.where(following, h, h_cmd), p_cmd, torch.where(following, cap, v_cmd)], dim=1)
        turned = torch.where(following, turned + h, turned)
        return command, (mode, side, turned, hemmed, stuck, lost, circling, can_turn, on)


    def _ahead(self, d):
        """``contract.nearest_echo`` of clean ranges (N, 1), without cleaning them again."""
        if self.way[0] == "forward":
            return d[:, 2:3]
        if self.way[0] == "path":
            d = torch.where(d <= self.path_within, d * self.path_cos, self.range_m)
        return d.amin(dim=1, keepdim=True)


def stages_metadata(hold: SonarHold, escape: TrapEscape) -> dict[str, str]:
    """A stateful file's metadata_props of the stages: the state's layout and initial value, the hold's and the
    escape's settings (all strings; ``memory_m`` only for an escape with the memory, contract 5)."""
    memory = escape.length is not None  # a file without the memory states no memory_m
    settings = ",".join(f"{k}={(int(v) if k in PERIODS else v)!r}" for k, v in escape.settings.items()
                        if memory or k != "memory_m")
    names, initial = (contract.STATE, contract.STATE_INITIAL) if memory else (contract.STATE_V3,
                                                                           contract.STATE_INITIAL_V3)
    return {"state_layout": ",".join(names), "state_initial": ",".join(map(repr, initial)),
            "hold_periods": repr(hold.hold_periods), "hold_confirm": repr(hold.confirm),
            "hold_stopped_periods": repr(hold.stopped_periods), "hold_stopped_mps": repr(hold.stopped_mps),
            "hold_stopped_confirm": repr(hold.stopped_confirm),
            "escape": settings}
