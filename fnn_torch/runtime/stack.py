"""``flown``: a controller file as ``python train.py``'s evaluation flies it, whatever its contract.

A contract-4 or -5 file holds the drift correction, the sonar hold and the trap escape itself (contract 5's
with its memory of a lost side echo): it flies as it is (with its escape off for ``escape=False``, fed the velocity
over ground for ``velocity=True``). A contract-3
file holds the hold and the escape (and flies behind the numpy drift correction for ``velocity=True``); a
contract-1 or -2 file flies behind the numpy stages, ``TrapEscape.wrap(HeldController.wrap(file))`` (in
``DriftCorrection`` for ``velocity=True``), which compute the same commands (``tests/test_stateful.py``,
``tests/test_velocity.py``).
"""

from __future__ import annotations

from fnn_torch.runtime.controller import OnnxController
from fnn_torch.runtime.drift import DriftCorrection
from fnn_torch.runtime.escape import TrapEscape
from fnn_torch.runtime.hold import HeldController


def flown(controller: OnnxController, hold_periods: int | None = None, escape: bool = True, velocity: bool = False):
    """``controller`` behind a ``hold_periods`` sonar hold (None: a stateful file's own, 2 periods for
    another, as python train.py flies it), with ``escape`` the trap escape, and with ``velocity`` the drift
    correction (it reads the velocity over ground that the simulator's Doppler log passes; off by default, as
    the networks are trained: without it); a stateful file whose own hold differs from ``hold_periods`` is
    refused (re-export it: ``python export.py``)."""
    if not getattr(controller, "stateful", False):
        held = HeldController.wrap(controller, 2 if hold_periods is None else hold_periods)
        stack = TrapEscape.wrap(held) if escape else held
        return DriftCorrection(stack) if velocity else stack
    own = int(controller.metadata.hold_periods)
    if hold_periods is not None and own != hold_periods:
        raise ValueError(f"{controller.path or 'this controller'} holds a sonar hold of {own} periods, not "
                         f"{hold_periods}; fly it with {own}, or export the run again with the hold you want "
                         f"(python export.py <run> --hold {hold_periods}, or --contract 2 for the numpy stages)")
    whole = controller.with_stages(escape, velocity)
    return DriftCorrection(whole) if velocity and not whole.has_velocity else whole
