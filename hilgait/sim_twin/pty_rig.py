"""The virtual rig: one process that owns a ``TwinRig`` (the twin behind a virtual AX-18 bus),
steps its physics in real time and serves virtual hardware driven by it on ptys.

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
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome
from hilgait.morphology import Morphology, morphology
from hilgait.robot.interface import HubReading
from hilgait.robot.jointmap import JointMap, default_joint_map, joint_map_from_dict
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.reality import Reality
from hilgait.sim_twin.virtual_hardware import RigAttachment, RigTruth, TwinRig

__all__ = ["AttachmentSpec", "RigAttachment", "RigHandle", "RigOdometer", "RigTruth", "start_rig"]

SPIN_S = 0.0  # wait for due replies in select (spinning starves the host on a 2-core machine)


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


class TruthSource(Protocol):
    """A rig that reports its ground truth: the rig process's ``RigHandle`` or the in-process ``SimRig``."""

    morphology: Morphology

    def truth(self) -> RigTruth: ...


class RigOdometer:
    """Ground-truth hub position from the rig (the ``Odometer`` a dry run uses without a sensor)."""

    def __init__(self, handle: TruthSource) -> None:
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
    physics: Reality = TwinPhysics(),
    lifted: bool = False,
) -> RigHandle:
    """Spawn the rig process; return once its bus port and attachments are ready.

    ``joint_map`` is the physical mounting of the virtual servos (default: the
    morphology's default map), so a driver with a wrong map sees wrong angles.
    ``physics``: the rig's own (a reality file), sent to the rig process as data. ``lifted``: the bench's
    world (``twin record --bench``): the robot lifted off the floor, the hub locked.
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
        target=_serve, args=(child, morph.name, jmap.to_dict(), faults, wire_time, tuple(attachments), None if q0 is None else list(q0), physics, lifted),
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
    """The rig process's state: a ``TwinRig`` on the wall clock, its bus served on a pty."""

    def __init__(
        self, morph_name: str, jmap: JointMap, faults: Faults, wire_time: bool, specs: Sequence[AttachmentSpec], q0: list | None,
        physics: Reality = TwinPhysics(), lifted: bool = False,
    ) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline, before any host opens it
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self.slave)
        self.attachments = [spec.build() for spec in specs]
        self.core = TwinRig(morph_name, jmap, faults, wire_time, self.attachments, q0, time.monotonic(), physics, lifted)
        self.replies: list[tuple[float, bytes]] = []

    def on_bytes(self, data: bytes, now: float) -> None:
        self.replies.extend(self.core.receive(data, now))
        self.replies.sort(key=lambda r: r[0])

    def send_due(self, now: float) -> None:
        while self.replies and self.replies[0][0] <= now:
            _, raw = self.replies.pop(0)
            try:
                os.write(self.master, raw)
            except OSError:
                pass  # nobody listening: the bytes are lost, as on a real bus

    def close(self) -> None:
        self.core.close()
        os.close(self.master)
        os.close(self.slave)


def _serve(
    conn: Any, morph_name: str, jmap_dict: dict, faults: Faults, wire_time: bool, specs: Sequence[AttachmentSpec], q0: list | None,
    physics: Reality = TwinPhysics(), lifted: bool = False,
) -> None:
    # The terminal's Ctrl-C goes to the whole foreground process group: the rig must outlive it,
    # so the session can still switch every servo off before the parent ends the rig.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        rig = _Rig(morph_name, joint_map_from_dict(jmap_dict), faults, wire_time, specs, q0, physics, lifted)
    except Exception as exc:  # report, do not hang the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    described: list[dict[str, Any]] = [a.describe() if hasattr(a, "describe") else {} for a in rig.attachments]
    conn.send(("ready", (rig.port, described)))
    fds = [rig.master, conn.fileno()]
    try:
        while True:
            now = time.monotonic()
            rig.send_due(now)
            if now >= rig.core.next_step_at():
                rig.core.step(now)
            wake = min(rig.core.next_step_at(), rig.replies[0][0] if rig.replies else float("inf"))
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
                        conn.send(("ok", rig.core.truth()))
                    elif kind == "reset":
                        rig.replies.clear()
                        rig.core.reset(args[0], time.monotonic())
                        conn.send(("ok", None))
                    elif kind == "inject":
                        rig.core.inject(args[0], time.monotonic())
                        conn.send(("ok", None))
                    elif kind == "new_trial":
                        rig.core.twin.new_trial()  # the new draw's torque scale applies to the bus's current registers
                        conn.send(("ok", None))
                    else:
                        conn.send(("error", f"unknown request {kind!r}"))
                except Exception as exc:
                    conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        rig.close()
