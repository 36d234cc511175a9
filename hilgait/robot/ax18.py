"""The AX-18A's control table as data, and the paired unit conversions at the bus edge.

Everything inside hilgait is SI; these pure functions are the only place raw
register values become radians, rad/s, N m, volts or degrees Celsius. Tick
convention: 1024 ticks over 300 degrees, 512 = centre, ticks grow
counter-clockwise (CCW) seen from the horn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilgait.morphology import AX18_STALL_TORQUE_NM, AX18_TICK_RAD

MODEL_NUMBER = 18
CENTRE_TICK = 512
MAX_TICK = 1023
SPEED_UNIT_RAD_S = 0.111 * 2.0 * math.pi / 60.0  # present/moving speed: 0.111 rpm per unit
DIRECTION_BIT = 1 << 10  # speed and load: bit 10 set = clockwise


@dataclass(frozen=True)
class Register:
    """One control-table entry: address, size in bytes, power-on default, valid range."""

    name: str
    address: int
    size: int
    default: int
    writable: bool = True
    high: int = 255  # largest value a write may carry (range error above)

    @property
    def eeprom(self) -> bool:
        return self.address < 24


#: AX-18A control table (e-manual). Defaults are the factory values; present values are physics.
CONTROL_TABLE: tuple[Register, ...] = (
    Register("model_number", 0, 2, MODEL_NUMBER, writable=False),
    Register("firmware_version", 2, 1, 41, writable=False),
    Register("id", 3, 1, 1, high=253),
    Register("baud_rate", 4, 1, 1, high=254),
    Register("return_delay_time", 5, 1, 250, high=254),  # 2 us units
    Register("cw_angle_limit", 6, 2, 0, high=1023),
    Register("ccw_angle_limit", 8, 2, 1023, high=1023),
    Register("temperature_limit", 11, 1, 75, high=99),  # C
    Register("min_voltage_limit", 12, 1, 60, high=250),  # 0.1 V
    Register("max_voltage_limit", 13, 1, 140, high=250),  # 0.1 V
    Register("max_torque", 14, 2, 1023, high=1023),
    Register("status_return_level", 16, 1, 2, high=2),
    Register("alarm_led", 17, 1, 0x24, high=127),
    Register("shutdown", 18, 1, 0x24, high=127),
    Register("torque_enable", 24, 1, 0, high=1),
    Register("led", 25, 1, 0, high=1),
    Register("cw_compliance_margin", 26, 1, 1),
    Register("ccw_compliance_margin", 27, 1, 1),
    Register("cw_compliance_slope", 28, 1, 32, high=254),
    Register("ccw_compliance_slope", 29, 1, 32, high=254),
    Register("goal_position", 30, 2, CENTRE_TICK, high=1023),
    Register("moving_speed", 32, 2, 0, high=2047),
    Register("torque_limit", 34, 2, 1023, high=1023),
    Register("present_position", 36, 2, CENTRE_TICK, writable=False),
    Register("present_speed", 38, 2, 0, writable=False),
    Register("present_load", 40, 2, 0, writable=False),
    Register("present_voltage", 42, 1, 120, writable=False),
    Register("present_temperature", 43, 1, 25, writable=False),
    Register("registered", 44, 1, 0, writable=False),
    Register("moving", 46, 1, 0, writable=False),
    Register("lock", 47, 1, 0, high=1),
    Register("punch", 48, 2, 32, high=1023),
)
REG: dict[str, Register] = {r.name: r for r in CONTROL_TABLE}
TABLE_SIZE = 50  # bytes 0..49

#: Baud-rate register value n <-> bit/s: 2,000,000 / (n + 1) (nominal rates the AX accepts).
BAUD_REGISTER: dict[int, int] = {1_000_000: 1, 500_000: 3, 400_000: 4, 250_000: 7, 200_000: 9, 115_200: 16, 57_600: 34, 19_200: 103, 9_600: 207}


def baud_register(baud: int) -> int:
    """The baud-rate register value for ``baud`` bit/s; an error lists the rates the AX supports."""
    try:
        return BAUD_REGISTER[baud]
    except KeyError:
        raise ValueError(f"baud {baud} is not an AX-18 rate: choose one of {', '.join(map(str, BAUD_REGISTER))}") from None


def baud_from_register(n: int) -> float:
    """Actual bit/s for register value n: 2 Mbit/s / (n + 1)."""
    return 2_000_000.0 / (n + 1)


def ticks_to_rad(ticks: np.ndarray | int) -> np.ndarray:
    """Servo-frame angle: q = (ticks - 512) x 300 deg / 1024."""
    return (np.asarray(ticks, dtype=float) - CENTRE_TICK) * AX18_TICK_RAD


def rad_to_ticks(rad: np.ndarray | float) -> np.ndarray:
    """Inverse of ``ticks_to_rad``, rounded to the nearest tick and clipped to 0..1023."""
    return np.clip(np.round(np.asarray(rad, dtype=float) / AX18_TICK_RAD) + CENTRE_TICK, 0, MAX_TICK).astype(int)


def _signed(raw: np.ndarray | int) -> np.ndarray:
    raw = np.asarray(raw, dtype=int)
    return np.where(raw & DIRECTION_BIT, -(raw & 0x3FF), raw & 0x3FF)


def _unsigned(value: np.ndarray) -> np.ndarray:
    mag = np.clip(np.abs(np.round(value)), 0, 1023).astype(int)
    return np.where(value < 0, mag | DIRECTION_BIT, mag)


def speed_raw_to_rad_s(raw: np.ndarray | int) -> np.ndarray:
    """Present speed register (bit 10 = CW) to signed rad/s, CCW positive: 0.111 rpm per unit."""
    return _signed(raw) * SPEED_UNIT_RAD_S


def rad_s_to_speed_raw(rad_s: np.ndarray | float) -> np.ndarray:
    """Inverse of ``speed_raw_to_rad_s`` (magnitude saturates at 1023 units, ~11.9 rad/s)."""
    return _unsigned(np.asarray(rad_s, dtype=float) / SPEED_UNIT_RAD_S)


def load_raw_to_nm(raw: np.ndarray | int, max_torque_nm: float = AX18_STALL_TORQUE_NM) -> np.ndarray:
    """Present load (fraction x 1023 of max torque, bit 10 = CW) to signed N m, CCW positive."""
    return _signed(raw) / 1023.0 * max_torque_nm


def nm_to_load_raw(nm: np.ndarray | float, max_torque_nm: float = AX18_STALL_TORQUE_NM) -> np.ndarray:
    """Inverse of ``load_raw_to_nm``."""
    return _unsigned(np.asarray(nm, dtype=float) / max_torque_nm * 1023.0)


def voltage_raw_to_v(raw: int) -> float:
    """Present voltage register: 0.1 V per unit."""
    return raw / 10.0


def v_to_voltage_raw(volts: float) -> int:
    return int(round(volts * 10.0))


def temperature_raw_to_c(raw: int) -> float:
    """Present temperature register: 1 C per unit."""
    return float(raw)


def moving_speed_raw(rad_s: float) -> int:
    """Moving-speed register for a speed cap in rad/s (0 = the servo's maximum, no cap)."""
    if rad_s <= 0.0:
        return 0
    return int(min(1023, max(1, round(rad_s / SPEED_UNIT_RAD_S))))
