"""The virtual rig: one process that owns a ``TwinRobot``, steps its physics in real
time and serves virtual hardware driven by it.

``start_rig(...)`` spawns the process and returns a ``RigHandle``: ``port`` is
the pty path of the virtual AX-18 bus (point dynamixel-sdk or the driver at it),
``truth()`` gives ground truth (hub yaw/pitch, joint angles, per-servo torque
enable and temperature), ``reset(q0)``, ``inject(...)`` faults at run time, and
``close()``. The bus is served from this separate process, not a thread: a
thread shares the host's GIL and doubles every round trip.

Other virtual devices live in the same process, driven by the same twin: pass
``attachments``, each an ``AttachmentSpec`` naming a factory
(``"package.module:callable"`` or a top-level callable) and its keyword
arguments. The factory runs in the rig process and returns a ``RigAttachment``;
``on_tick`` is called after every physics step (240 Hz) with ``t`` in
``time.monotonic()`` seconds (the host's ``WallClock``), the hub yaw (unwrapped,
rad, positive = forward) and the beam pitch (rad). If it has ``describe() ->
dict`` (e.g. ``{"port": "/dev/pts/7"}``), the handle's ``attachments`` lists it.

``physics`` is the rig's own physics (``--reality FILE``; default: the twin's),
apart from whatever twin the host's optimizer uses. With per-trial variation
it draws a new trial at every ``reset`` and ``new_trial()`` (a dry run calls
it before each trial: the robot walks on, it is not rebuilt).
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
import select
import signal
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome
from hilgait.morphology import AX18_MAX_SPEED_RAD_S, AX18_STALL_TORQUE_NM, morphology
from hilgait.robot import ax18
from hilgait.robot.interface import HubReading
from hilgait.robot.jointmap import JointMap, default_joint_map, joint_map_from_dict
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.twin import PHYSICS_HZ, TwinRobot, pybullet  # pybullet imported quietly there
from hilgait.sim_twin.virtual_bus import Silence, VirtualBus, thermal_step

SPIN_S = 0.0  # wait for due replies in select (spinning starves the host on a 2-core machine)


@runtime_checkable
class RigAttachment(Protocol):
    """A virtual device in the rig process, driven by the twin after every physics step."""

    def on_tick(self, t: float, yaw: float, pitch: float) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class AttachmentSpec:
    """How the rig process builds an attachment: ``factory(**kwargs)``; both must pickle."""

    factory: str | Callable[..., RigAttachment]  # "package.module:callable" or a top-level callable
    kwargs: dict[str, Any] = field(default_factory=dict)

    def build(self) -> RigAttachment:
        factory = self.factory
        if isinstance(factory, str):
            module, _, name = factory.partition(":")
            if not name:
                raise ValueError(f"attachment factory {factory!r} must look like 'package.module:callable'")
            factory = getattr(importlib.import_module(module), name)
        attachment = factory(**self.kwargs)
        if not isinstance(attachment, RigAttachment):
            raise TypeError(f"attachment factory {self.factory!r} returned {attachment!r}, which has no on_tick/close")
        return attachment


@dataclass(frozen=True)
class RigTruth:
    t: float  # time.monotonic() of the physics step
    yaw: float  # rad, unwrapped hub angle
    pitch: float  # rad
    q: tuple[float, ...]  # rad, joint angles in the morphology's order
    torque: tuple[bool, ...]  # torque enable register per servo
    temperature: tuple[float, ...]  # C, the thermal model per servo
    goal_ticks: tuple[int, ...]
    stats: dict[str, int]  # bus counters: packets, replies, dropped, corrupted, checksum_errors


class RigHandle:
    """The parent's side of a running rig; a context manager that closes it."""

    def __init__(self, process: multiprocessing.process.BaseProcess, conn: Any, port: str, attachments: tuple[dict, ...], morphology_name: str) -> None:
        self._process, self._conn = process, conn
        self._lock = threading.Lock()  # one request at a time: the camera thread asks for truth too
        self.port = port
        self.attachments = attachments
        self.morphology = morphology(morphology_name)

    def _ask(self, *message: Any) -> Any:
        with self._lock:
            self._conn.send(message)
            kind, value = self._conn.recv()
        if kind == "error":
            raise RuntimeError(f"virtual rig: {value}")
        return value

    def truth(self) -> RigTruth:
        return self._ask("truth")

    def reset(self, q0: Sequence[float] | None = None) -> None:
        """Rebuild the world at rest in pose ``q0`` (rad), every servo's torque off, goals at present;
        physics waits (the robot is held) until the first servo's torque is enabled."""
        self._ask("reset", None if q0 is None else [float(x) for x in q0])

    def new_trial(self) -> None:
        """A new trial of the rig's physics where the robot is (a varying rig's next draw of friction and warmth)."""
        self._ask("new_trial")

    def inject(self, **faults: Any) -> None:
        """Change faults now: ``drop=``, ``corrupt=`` (fractions), ``heat=(servo index, C)``, ``silent=seconds``, ``voltage=V``,
        ``block=servo index`` (that joint cannot move until ``reset``)."""
        self._ask("inject", faults)

    def odometer(self) -> RigOdometer:
        return RigOdometer(self)

    def close(self) -> None:
        if self._process.is_alive():
            try:
                self._ask("stop")
            except (OSError, EOFError):
                pass
            self._process.join(5.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(5.0)
        self._conn.close()

    def __enter__(self) -> RigHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RigOdometer:
    """Ground-truth hub position from the rig (the ``Odometer`` a dry run uses without a sensor)."""

    def __init__(self, handle: RigHandle) -> None:
        self._handle = handle

    def read(self) -> HubReading:
        s = self._handle.truth()
        return HubReading(t=s.t, angle=s.yaw, arc=s.yaw * self._handle.morphology.hub_radius, sigma=0.0, pitch=s.pitch)


def start_rig(
    morphology_name: str = "active",
    *,
    joint_map: JointMap | None = None,
    faults: Faults = Faults(),
    wire_time: bool = False,
    attachments: Sequence[AttachmentSpec] = (),
    q0: Sequence[float] | None = None,
    timeout_s: float = 60.0,
    physics: TwinPhysics = TwinPhysics(),
) -> RigHandle:
    """Spawn the rig process; return once its bus port and attachments are ready.

    ``joint_map`` is the physical mounting of the virtual servos (default: the
    morphology's default map), so a driver with a wrong map sees wrong angles.
    ``physics``: the rig's own (a reality file), sent to the rig process as data.
    """
    morph = morphology(morphology_name)
    if q0 is None:  # the default gait's start pose: feet on the ground (q = 0 would put them through it)
        q0 = joint_trajectory(default_genome(morph), morph, np.zeros(1)).q[0]
    jmap = joint_map or default_joint_map(morph)
    jmap.check_for(morph)
    faults.check_servos(len(jmap.joints))  # before the rig process exists: a clear error, not its traceback
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    process = ctx.Process(
        target=_serve, args=(child, morph.name, jmap.to_dict(), faults, wire_time, tuple(attachments), None if q0 is None else list(q0), physics),
        name="hilgait-virtual-rig", daemon=True,
    )
    process.start()
    child.close()
    if not parent.poll(timeout_s):
        process.terminate()
        raise RuntimeError(f"virtual rig did not start within {timeout_s} s")
    try:
        kind, value = parent.recv()
    except EOFError:
        raise RuntimeError(f"virtual rig process died on start (exit code {process.exitcode})") from None
    if kind == "error":
        process.join(5.0)
        raise RuntimeError(f"virtual rig failed to start: {value}")
    port, described = value
    return RigHandle(process, parent, port, tuple(described), morph.name)


class _Rig:
    """The rig process's state: twin, bus, thermal model, attachments, pty."""

    def __init__(
        self, morph_name: str, jmap: JointMap, faults: Faults, wire_time: bool, specs: Sequence[AttachmentSpec], q0: list | None,
        physics: TwinPhysics = TwinPhysics(),
    ) -> None:
        self.morph = morphology(morph_name)
        self.jmap = jmap
        self.twin = TwinRobot(self.morph, physics)
        self.bus = VirtualBus(jmap.ids, faults, wire_time)
        self.temps = np.array([float(s.get("present_temperature")) for s in self.bus.servos])
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline, before any host opens it
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self.slave)
        self.attachments = [spec.build() for spec in specs]
        self.replies: list[tuple[float, bytes]] = []
        self._last: tuple | None = None
        self.reset(q0)
        if faults.silent is not None:
            at, duration = faults.silent
            self.bus.silence = Silence(self.t0 + at, self.t0 + at + duration)

    def reset(self, q0: list | None) -> None:
        """Rebuild the world in pose q0, held still (physics paused) until a servo's torque comes on,
        as a person holds the robot while the driver starts: limp legs would fold in 30 ms."""
        self.twin.reset(None if q0 is None else np.asarray(q0, dtype=float))
        self.held = True
        self.t0 = time.monotonic()
        self._publish()
        for s, p in zip(self.bus.servos, self._present_ticks()):
            s.set("torque_enable", 0)
            s.set("goal_position", int(p))
        self._command()

    def _present_ticks(self) -> np.ndarray:
        return self.jmap.to_ticks(self.twin.read().position, clamp=False)

    def _command(self) -> None:
        """Bus registers -> the twin's servos: goal, torque enable, torque limit and speed cap."""
        bus = self.bus
        speed = np.array([s.get("moving_speed") & 0x3FF for s in bus.servos]) * ax18.SPEED_UNIT_RAD_S
        vmax = np.where(speed > 0, np.minimum(speed, AX18_MAX_SPEED_RAD_S), AX18_MAX_SPEED_RAD_S)
        self._last = (bus.goal_ticks().tobytes(), bus.torque().tobytes(), bus.torque_limit().tobytes(), vmax.tobytes())
        self.twin.command(
            self.jmap.to_rad(bus.goal_ticks()), enabled=bus.torque(), torque_limit=bus.torque_limit() * AX18_STALL_TORQUE_NM, speed_limit=vmax
        )

    def _command_if_changed(self) -> None:
        bus = self.bus
        speed = np.array([s.get("moving_speed") & 0x3FF for s in bus.servos]) * ax18.SPEED_UNIT_RAD_S
        vmax = np.where(speed > 0, np.minimum(speed, AX18_MAX_SPEED_RAD_S), AX18_MAX_SPEED_RAD_S)
        if (bus.goal_ticks().tobytes(), bus.torque().tobytes(), bus.torque_limit().tobytes(), vmax.tobytes()) != self._last:
            self._command()

    def _publish(self) -> None:
        """Twin state -> present registers."""
        state = self.twin.read()
        sign = self.jmap.servo_sign()
        self.bus.set_present(
            self._present_ticks(), ax18.rad_s_to_speed_raw(sign * state.velocity), ax18.nm_to_load_raw(sign * state.effort), self.temps,
        )
        self._command_if_changed()  # an overheat shutdown turns a servo's torque off

    def physics(self, now: float) -> None:
        if self.held:
            if not self.bus.torque().any():
                idle = now - self.t0 - self.twin.sim_time  # since the last call
                self.t0 = now - self.twin.sim_time
                self.temps = thermal_step(self.temps, np.zeros_like(self.temps), idle)  # held servos cool
                self._publish()
                yaw, pitch = self.twin.hub_angles()
                for a in self.attachments:  # a held robot is still: its sensors go on streaming
                    a.on_tick(now, yaw, pitch)
                return
            self.held = False
        before = self.twin.sim_time
        if now - self.t0 - before > 0.25:  # far behind (a long pause): skip ahead rather than race
            self.t0 = now - before - 1.0 / PHYSICS_HZ
        self.twin.step_until(now - self.t0)
        dt = self.twin.sim_time - before
        self.temps = thermal_step(self.temps, np.abs(self.twin.read().effort), dt, self.bus.torque())  # torque off: it only cools
        self._publish()
        yaw, pitch = self.twin.hub_angles()
        for a in self.attachments:
            a.on_tick(now, yaw, pitch)

    def next_step_at(self) -> float:
        return self.t0 + self.twin.sim_time + 1.0 / PHYSICS_HZ

    def on_bytes(self, data: bytes, now: float) -> None:
        self.replies.extend(self.bus.receive(data, now))
        self.replies.sort(key=lambda r: r[0])
        self._command_if_changed()

    def send_due(self, now: float) -> None:
        while self.replies and self.replies[0][0] <= now:
            _, raw = self.replies.pop(0)
            try:
                os.write(self.master, raw)
            except OSError:
                pass  # nobody listening: the bytes are lost, as on a real bus

    def truth(self) -> RigTruth:
        yaw, pitch = self.twin.hub_angles()
        return RigTruth(
            t=self.t0 + self.twin.sim_time, yaw=yaw, pitch=pitch, q=tuple(float(x) for x in self.twin.read().position),
            torque=tuple(bool(x) for x in self.bus.torque()), temperature=tuple(float(x) for x in self.temps),
            goal_ticks=tuple(int(x) for x in self.bus.goal_ticks()), stats=dict(self.bus.stats),
        )

    def inject(self, faults: dict) -> None:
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
                now = time.monotonic()
                bus.silence = Silence(now, now + float(value))
            elif key == "voltage":
                for s in bus.servos:
                    s.set("present_voltage", ax18.v_to_voltage_raw(float(value)))
            elif key == "block":  # a blocked joint: servo index `value` locked to its parent link where it is, until reset
                tw, j = self.twin, self.twin._joints[int(value)]
                parent = pybullet.getJointInfo(tw._body, j, physicsClientId=tw._cid)[16]
                at = (pybullet.getLinkState(tw._body, parent, physicsClientId=tw._cid)[:2] if parent >= 0
                      else pybullet.getBasePositionAndOrientation(tw._body, physicsClientId=tw._cid))
                rel = pybullet.multiplyTransforms(*pybullet.invertTransform(*at), *pybullet.getLinkState(tw._body, j, physicsClientId=tw._cid)[:2])
                pybullet.createConstraint(tw._body, parent, tw._body, j, pybullet.JOINT_FIXED, [0, 0, 0], rel[0], [0, 0, 0], rel[1], physicsClientId=tw._cid)
            else:
                raise ValueError(f"unknown fault {key!r}: use drop, corrupt, heat, silent, voltage or block")
        self._publish()

    def close(self) -> None:
        for a in self.attachments:
            a.close()
        self.twin.close()
        os.close(self.master)
        os.close(self.slave)


def _serve(
    conn: Any, morph_name: str, jmap_dict: dict, faults: Faults, wire_time: bool, specs: Sequence[AttachmentSpec], q0: list | None,
    physics: TwinPhysics = TwinPhysics(),
) -> None:
    # The terminal's Ctrl-C goes to the whole foreground process group: the rig must outlive it,
    # so the session can still switch every servo off before the parent ends the rig.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        rig = _Rig(morph_name, joint_map_from_dict(jmap_dict), faults, wire_time, specs, q0, physics)
    except Exception as exc:  # report, do not hang the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    described = [a.describe() if hasattr(a, "describe") else {} for a in rig.attachments]
    conn.send(("ready", (rig.port, described)))
    fds = [rig.master, conn.fileno()]
    try:
        while True:
            now = time.monotonic()
            rig.send_due(now)
            if now >= rig.next_step_at():
                rig.physics(now)
            wake = min(rig.next_step_at(), rig.replies[0][0] if rig.replies else float("inf"))
            wait = wake - time.monotonic() - SPIN_S
            readable, _, _ = select.select(fds, [], [], max(wait, 0.0))
            if rig.master in readable:
                try:
                    data = os.read(rig.master, 4096)
                except (BlockingIOError, OSError):
                    data = b""
                if data:
                    rig.on_bytes(data, time.monotonic())
                    rig.send_due(time.monotonic())
            if conn.fileno() in readable:
                try:
                    message = conn.recv()
                except (EOFError, OSError):
                    break  # the parent is gone
                kind, args = message[0], message[1:]
                if kind == "stop":
                    conn.send(("ok", None))
                    break
                try:
                    if kind == "truth":
                        conn.send(("ok", rig.truth()))
                    elif kind == "reset":
                        rig.replies.clear()
                        rig.reset(args[0])
                        conn.send(("ok", None))
                    elif kind == "inject":
                        rig.inject(args[0])
                        conn.send(("ok", None))
                    elif kind == "new_trial":
                        rig.twin.new_trial()  # the new draw's torque scale applies to the bus's current registers
                        conn.send(("ok", None))
                    else:
                        conn.send(("error", f"unknown request {kind!r}"))
                except Exception as exc:
                    conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        rig.close()
