"""``TwinRig``: the twin behind a virtual AX-18 bus (physics, bus registers, thermal model, attached sensors), stepped by whoever owns time.

It has no time of its own and no I/O: ``step(now)`` advances physics to
``now`` (one 240 Hz step when called at ``next_step_at()``), ``receive(data, now)``
is the bus's side of the wire. The virtual rig process (``pty_rig``) calls
them on the wall clock and serves the bus on a pty; the in-process rig
(``inprocess_rig``) is a ``Stepper`` of a ``SimClock`` and serves it through a
``LoopbackPort``. Either way the same code decides what the servos report.

After a ``reset`` the robot is held still (physics paused, servos cooling, sensors
streaming) until a servo's torque comes on, as a person holds the robot while the
driver starts: limp legs would fold in 30 ms. Attachments (``RigAttachment``)
get ``on_tick(t, yaw, pitch)`` after every step, ``t`` on the owner's clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol, cast, runtime_checkable

import numpy as np

from hilgait.morphology import AX18_MAX_SPEED_RAD_S, AX18_STALL_TORQUE_NM, AX18_TICK_RAD, morphology
from hilgait.robot import ax18
from hilgait.robot.ax18 import REG
from hilgait.robot.interface import JointState
from hilgait.robot.jointmap import JointMap
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.reality import Reality, build_robot
from hilgait.sim_twin.twin import PHYSICS_HZ, TwinRobot, pybullet  # pybullet imported quietly there
from hilgait.sim_twin.virtual_bus import Silence, VirtualBus, thermal_step

CATCH_UP_S = 0.25  # a step this far behind (a long pause on the wall clock) skips ahead rather than races
_TEMP_LIMIT = REG["temperature_limit"].address


def _signed_raw(value: float) -> int:
    """``ax18``'s signed register for one value in register units: magnitude rounded and capped at 1023, bit 10 = negative."""
    mag = min(abs(round(value)), 1023)
    return mag | ax18.DIRECTION_BIT if value < 0 else mag


@runtime_checkable
class RigAttachment(Protocol):
    """A virtual device driven by the twin after every physics step."""

    def on_tick(self, t: float, yaw: float, pitch: float) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class RigTruth:
    t: float  # the owner's clock at the physics step (time.monotonic() in the rig process, simulated time in process)
    yaw: float  # rad, unwrapped hub angle
    pitch: float  # rad
    q: tuple[float, ...]  # rad, joint angles in the morphology's order
    torque: tuple[bool, ...]  # torque enable register per servo
    temperature: tuple[float, ...]  # C, the thermal model per servo
    goal_ticks: tuple[int, ...]
    stats: dict[str, int]  # bus counters: packets, replies, dropped, corrupted, checksum_errors


class TwinRig:
    """Twin, virtual bus, thermal model and attachments; ``now`` is always the owner's clock."""

    def __init__(
        self, morph_name: str, jmap: JointMap, faults: Faults, wire_time: bool, attachments: Sequence[RigAttachment], q0: Sequence[float] | None,
        now: float, physics: Reality = TwinPhysics(), lifted: bool = False,
    ) -> None:
        self.morph = morphology(morph_name)
        self.jmap = jmap
        self._dirs = [j.direction for j in jmap.joints]  # per servo: its sign and centre tick (``_present_registers``)
        self._centres = [ax18.CENTRE_TICK + j.zero_offset_ticks for j in jmap.joints]
        self.twin = build_robot(self.morph, physics, lifted=lifted)  # the PyBullet twin, or the outside rig (MuJoCo); lifted: the bench's world
        self.bus = VirtualBus(jmap.ids, faults, wire_time)
        self.temps = np.array([float(s.get("present_temperature")) for s in self.bus.servos])
        self.attachments = list(attachments)
        self._last: tuple[bytes, bytes] | None = None  # what ``_command`` last sent: (enables and limits, goals)
        self._stale = False  # physics stepped since the present registers were last written
        self._state: JointState | None = None  # the twin's reading at the step and trial of ``_state_at`` (read once a step)
        self._state_at: tuple[float, int] | None = None
        self.reset(q0, now)
        if faults.silent is not None:
            at, duration = faults.silent
            self.bus.silence = Silence(self.t0 + at, self.t0 + at + duration)

    def reset(self, q0: Sequence[float] | None, now: float) -> None:
        """Rebuild the world in pose q0, held still until a servo's torque comes on; every torque off, goals at present."""
        self.twin.reset(None if q0 is None else np.asarray(q0, dtype=float))
        self._state = None
        self.held = True
        self.t0 = now
        self._publish()
        for s, p in zip(self.bus.servos, self._present_ticks()):
            s.set("torque_enable", 0)
            s.set("goal_position", int(p))
        self._command()

    def _present_ticks(self, position: np.ndarray | None = None) -> np.ndarray:
        return self.jmap.to_ticks(self._read().position if position is None else position, clamp=False)

    def _read(self) -> JointState:
        """What the servos read at the current physics step (the twin's ``read``, once per step)."""
        at = (self.twin.sim_time, self.twin.trial)  # a new trial's draw (``twin.new_trial``) reads anew at the same step
        if self._state is None or at != self._state_at:
            self._state, self._state_at = self.twin.read(), at
        return self._state

    def _registers(self) -> tuple:
        bus = self.bus
        speed = np.array([s.get("moving_speed") & 0x3FF for s in bus.servos]) * ax18.SPEED_UNIT_RAD_S
        vmax = np.where(speed > 0, np.minimum(speed, AX18_MAX_SPEED_RAD_S), AX18_MAX_SPEED_RAD_S)
        return bus.goal_ticks(), bus.torque(), bus.torque_limit(), vmax

    def _signature(self) -> tuple[bytes, bytes]:
        """The raw bytes of every register ``_command`` reads: (max torque 14-15, torque enable 24, speed and torque limit 32-35; goals 30-31)."""
        tables = [s.table for s in self.bus.servos]
        return b"".join([t[14:16] + t[24:25] + t[32:36] for t in tables]), b"".join([t[30:32] for t in tables])

    def _command(self) -> None:
        """Bus registers -> the twin's servos: goal, torque enable, torque limit and speed cap."""
        goal, torque, limit, vmax = self._registers()
        self._last = self._signature()
        self.twin.command(self.jmap.to_rad(goal), enabled=torque, torque_limit=limit * AX18_STALL_TORQUE_NM, speed_limit=vmax)

    def _command_if_changed(self) -> None:
        """``_command`` if a register it reads changed; only goals (the control loop's writes): the twin's ``write``, the same command."""
        signature = self._signature()
        if self._last is None or signature[0] != self._last[0]:
            self._command()
        elif signature[1] != self._last[1]:
            self._last = signature
            self.twin.write(self.jmap.to_rad(self.bus.goal_ticks()))

    def _present_registers(self, state: JointState) -> tuple[list[int], list[int], list[int]]:
        """The present position, speed and load registers for ``state``: ``jmap.to_ticks(clamp=False)``, ``ax18.rad_s_to_speed_raw``
        and ``ax18.nm_to_load_raw`` in the servos' frames, in scalar arithmetic on six numbers (the same operations in the same
        order: the same registers, ``tests/test_dry_run_speed_paths.py``), a third of the time of the array calls."""
        ticks, speed, load = [], [], []
        for d, c, q, w, e in zip(self._dirs, self._centres, state.position.tolist(), state.velocity.tolist(), state.effort.tolist()):
            ticks.append(min(max(round(c + d * q / AX18_TICK_RAD), 0), ax18.MAX_TICK))
            speed.append(_signed_raw(float(d) * w / ax18.SPEED_UNIT_RAD_S))
            load.append(_signed_raw(float(d) * e / AX18_STALL_TORQUE_NM * 1023.0))
        return ticks, speed, load

    def _publish(self) -> None:
        """Twin state -> present registers."""
        self._stale = False
        shut = self.bus.set_present(*self._present_registers(self._read()), self.temps)
        if shut:  # an overheat shutdown turned a servo's torque off
            self._command()

    def next_step_at(self) -> float:
        return self.t0 + self.twin.sim_time + 1.0 / PHYSICS_HZ

    def step(self, now: float) -> None:
        """Physics up to ``now`` (held: only cooling), the present registers, then every attachment's ``on_tick``."""
        torque = self.bus.torque()
        if self.held and not torque.any():
            idle = now - self.t0 - self.twin.sim_time  # since the last call
            self.t0 = now - self.twin.sim_time
            self.temps = thermal_step(self.temps, np.zeros_like(self.temps), idle)  # held servos cool
        else:
            self.held = False
            before = self.twin.sim_time
            if now - self.t0 - before > CATCH_UP_S:
                self.t0 = now - before - 1.0 / PHYSICS_HZ
            self.twin.step_until(now - self.t0)
            dt = self.twin.sim_time - before
            self.temps = thermal_step(self.temps, np.abs(self._read().effort), dt, torque)  # torque off: it only cools
        # The present registers are written when the bus next needs them (a packet arrives: ``receive``), from this step's
        # state: the same bytes as writing them now. Now only if a servo is about to cross its temperature limit (its shutdown).
        self._stale = True
        if self.temps.max() + 1.0 >= min(s.table[_TEMP_LIMIT] for s in self.bus.servos):
            self._publish()
        yaw, pitch = self.twin.hub_angles()
        for a in self.attachments:  # a held robot is still: its sensors go on streaming
            a.on_tick(now, yaw, pitch)

    def receive(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        """The host's bytes at ``now`` -> the bus's replies ``[(due, bytes)]``; new goals and enables reach the twin at once."""
        if self._stale:
            self._publish()
        changes = self.bus.changes
        replies = self.bus.receive(data, now)
        if self.bus.changes != changes:
            self._command_if_changed()
        return replies

    def truth(self) -> RigTruth:
        yaw, pitch = self.twin.hub_angles()
        return RigTruth(
            t=self.t0 + self.twin.sim_time, yaw=yaw, pitch=pitch, q=tuple(float(x) for x in self.twin.read().position),
            torque=tuple(bool(x) for x in self.bus.torque()), temperature=tuple(float(x) for x in self.temps),
            goal_ticks=tuple(int(x) for x in self.bus.goal_ticks()), stats=dict(self.bus.stats),
        )

    def inject(self, faults: dict, now: float) -> None:
        """Change faults now: ``drop``, ``corrupt`` (fractions), ``usb_latency_ms``, ``heat=(servo index, C)``, ``silent=seconds``,
        ``voltage=V``, ``block=servo index`` (that joint cannot move until ``reset``)."""
        bus = self.bus
        for key, value in faults.items():
            if key == "drop":
                bus.faults = replace(bus.faults, drop=float(value))
            elif key == "corrupt":
                bus.faults = replace(bus.faults, corrupt=float(value))
            elif key == "usb_latency_ms":  # not a fault: the USB adapter's time per reply
                bus.faults = replace(bus.faults, usb_latency_ms=float(value))
            elif key == "heat":
                i, c = value
                self.temps[int(i)] = float(c)
            elif key == "silent":
                bus.silence = Silence(now, now + float(value))
            elif key == "voltage":
                for s in bus.servos:
                    s.set("present_voltage", ax18.v_to_voltage_raw(float(value)))
            elif key == "block" and not isinstance(self.twin, TwinRobot):
                self.twin.block(int(value))  # type: ignore[attr-defined]  # the outside rig locks its own joint
            elif key == "block":  # a blocked joint: servo index `value` locked to its parent link where it is, until reset
                tw = cast(TwinRobot, self.twin)
                j = tw._joints[int(value)]
                parent = pybullet.getJointInfo(tw._body, j, physicsClientId=tw._cid)[16]
                at = (pybullet.getLinkState(tw._body, parent, physicsClientId=tw._cid)[:2] if parent >= 0
                      else pybullet.getBasePositionAndOrientation(tw._body, physicsClientId=tw._cid))
                rel = pybullet.multiplyTransforms(*pybullet.invertTransform(*at), *pybullet.getLinkState(tw._body, j, physicsClientId=tw._cid)[:2])
                pybullet.createConstraint(tw._body, parent, tw._body, j, pybullet.JOINT_FIXED, [0, 0, 0], rel[0], [0, 0, 0], rel[1], physicsClientId=tw._cid)
            else:
                raise ValueError(f"unknown fault {key!r}: use drop, corrupt, usb_latency_ms, heat, silent, voltage or block")
        self._state = None  # a blocked joint, a new voltage: read the twin again
        self._publish()

    def close(self) -> None:
        for a in self.attachments:
            a.close()
        self.twin.close()
