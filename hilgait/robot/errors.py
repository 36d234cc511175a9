"""Typed failures of the robot layer: a servo's status error bits, a bus that stops
answering, and the safety policy's refusals. Each message names the fix."""

from __future__ import annotations

from enum import IntFlag


class ErrorBits(IntFlag):
    """The Protocol 1.0 status packet's error byte."""

    INPUT_VOLTAGE = 1 << 0
    ANGLE_LIMIT = 1 << 1
    OVERHEATING = 1 << 2
    RANGE = 1 << 3
    CHECKSUM = 1 << 4
    OVERLOAD = 1 << 5
    INSTRUCTION = 1 << 6


_FIXES = {
    ErrorBits.INPUT_VOLTAGE: "check the supply (charge or replace the battery)",
    ErrorBits.ANGLE_LIMIT: "a goal was outside the CW/CCW limits (check the joint map)",
    ErrorBits.OVERHEATING: "let the servo cool below its temperature limit",
    ErrorBits.RANGE: "a register value was out of range",
    ErrorBits.CHECKSUM: "the instruction was corrupted on the wire (check cabling)",
    ErrorBits.OVERLOAD: "the joint is blocked: free it, then power-cycle the servo",
    ErrorBits.INSTRUCTION: "undefined instruction or ACTION without REG_WRITE",
}


class RobotError(Exception):
    """Base class: anything that stops the robot layer."""


class ServoFault(RobotError):
    """A servo answered with non-zero error bits."""

    def __init__(self, servo_id: int, bits: int) -> None:
        self.id = servo_id
        self.bits = ErrorBits(bits & 0x7F)
        names = [str(b.name).lower() for b in ErrorBits if b in self.bits]
        fixes = "; ".join(_FIXES[b] for b in ErrorBits if b in self.bits)
        super().__init__(f"servo {servo_id} reports {', '.join(names) or 'no error'} (0x{int(self.bits):02x}): {fixes}")


class BusError(RobotError):
    """The bus failed: no reply, corrupt replies after the retries, or the port is gone."""


class SafetyStop(RobotError):
    """The safety policy refused to start, or stopped, a trial (heat, voltage, load)."""


class ThermalStop(SafetyStop):
    pass


class VoltageStop(SafetyStop):
    pass


class LoadStop(SafetyStop):
    pass
