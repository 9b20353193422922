"""``flown``: a controller file as ``python train.py``'s evaluation flies it, whatever its contract.

A contract-3 file holds the sonar hold and the trap escape itself: it flies as it is (with its escape off
for ``escape=False``). A contract-1 or -2 file flies behind the numpy stages, ``TrapEscape.wrap(
HeldController.wrap(file))``, which compute the same commands (``tests/test_stateful.py``).
"""

from __future__ import annotations

from fnn_torch.runtime.controller import OnnxController
from fnn_torch.runtime.escape import TrapEscape
from fnn_torch.runtime.hold import HeldController


def flown(controller: OnnxController, hold_periods: int | None = None, escape: bool = True):
    """``controller`` behind a ``hold_periods`` sonar hold (None: a contract-3 file's own, 2 periods for another,
    as python train.py flies it) and, with ``escape``, the trap escape; a contract-3 file whose own hold differs
    from ``hold_periods`` is refused (re-export it: ``python export.py``)."""
    if not getattr(controller, "stateful", False):
        held = HeldController.wrap(controller, 2 if hold_periods is None else hold_periods)
        return TrapEscape.wrap(held) if escape else held
    own = int(controller.metadata.hold_periods)
    if hold_periods is not None and own != hold_periods:
        raise ValueError(f"{controller.path or 'this controller'} holds a sonar hold of {own} periods, not "
                         f"{hold_periods}; fly it with {own}, or export the run again with the hold you want "
                         f"(python export.py <run> --hold {hold_periods}, or --contract 2 for the numpy stages)")
    return controller.with_escape(escape)
