"""The servo bus tools a user runs before a session: ``doctor`` (what to fix) and ``scan`` (who answers), with the baud check."""

from __future__ import annotations

from hilgait.errors import UserError
from hilgait.robot import ax18
from hilgait.robot.doctor import doctor as run_doctor
from hilgait.robot.doctor import scan_bus
from hilgait.robot.errors import RobotError


def check_baud(baud: int) -> None:
    """Refuse a ``--baud`` the AX-18 cannot run at, listing the ones it can, before any port is opened."""
    if baud not in ax18.BAUD_REGISTER:
        raise UserError(f"baud {baud} is not an AX-18 rate: choose one of {', '.join(map(str, ax18.BAUD_REGISTER))}")


def doctor(port: str, baud: int, morphology: str, joint_map: str | None) -> int:
    """``hilgait doctor``: 0 when the bus is ready for a session, 1 with the fixes printed; a bus that will not open is one line."""
    check_baud(baud)
    try:
        return run_doctor(port, baud, morphology, joint_map)
    except RobotError as exc:
        raise UserError(str(exc)) from None


def scan(port: str, baud: int, ids: range) -> int:
    """``hilgait scan``: every servo that answers in ``ids``, with its model, firmware, limits, heat and voltage."""
    check_baud(baud)
    return scan_bus(port, baud, ids)
