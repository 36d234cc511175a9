"""Assemble what an on-robot session drives: the robot and the hub odometer, on the rig or in a dry run.

``open_hardware`` builds the real thing from the config: the Dynamixel driver
(joint map + calibrated zero offsets + safety policy), the hub encoder and/or
the camera tracker, fused by the Kalman filter. ``open_dry_run`` builds the
very same driver, reader, tracker and filter against virtual hardware, all
driven by one twin: by default in this process on simulated time (``SimRig``:
the bus through an in-process loopback port, the encoder's lines through an
in-process cable, a camera frame rendered and tracked at each of its frame
times; deterministic at any host load, faster than real time), or with
``realtime=True`` in real time (the rig process serving the bus and the
encoder on ptys, the synthetic camera rendered here from the rig's ground
truth at 30 fps by a thread). Both are context managers that close
everything, whatever happens inside.
"""

from __future__ import annotations

import contextlib
import functools
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from hilgait.calibration.file import Calibration, CameraCal, MarkerCal, calibration_from_text, load_calibration
from hilgait.morphology import AX18_TICK_RAD, morphology
from hilgait.robot.camera import CameraFeed, MarkerTracker, VideoSource
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.encoder import HubEncoder
from hilgait.robot.fusion import FusedOdometer
from hilgait.robot.interface import Odometer
from hilgait.robot.jointmap import JointMap, default_joint_map, load_joint_map
from hilgait.robot.ports import require_port
from hilgait.robot.safety import SafetyPolicy
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.sim_twin.odometry_trial import synthetic_calibration
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.pty_rig import RigHandle, start_rig
from hilgait.sim_twin.reality import Reality, is_varying_reality
from hilgait.sim_twin.rehearsal import ENCODER_COUNTS_PER_LAP, encoder_spec, linked_morphology
from hilgait.sim_twin.synthetic_camera import SyntheticCamera
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trials.evaluation.robot import RigRobot
from hilgait.trials.session.config import Config, ConfigError

# A dry run's camera drops 5 % of frames and its USB adapter adds 1 ms to every reply (an FTDI adapter at a 1 ms
# latency timer) unless told otherwise.
DRY_RUN_FAULTS = Faults(lost_frames=0.05, usb_latency_ms=1.0)

CAMERA_FPS = 30.0


@dataclass
class Rig:
    """What an on-robot session drives: the robot and the hub odometer (and, in a dry run, the virtual rig)."""

    robot: RigRobot
    odometer: Odometer
    truth: Odometer | None = None  # the twin's ground truth, in a dry run
    handle: RigHandle | SimRig | None = None  # the virtual rig (its process, or in process), in a dry run (for fault injection)
    # Before each trial, with the gait's start pose: the twin rebuilds its world there, so every
    # trial (and every resumed session) is repeatable; real robots move there instead (None); a dry
    # run on a varying reality starts the rig's next trial (its next draw) and moves there too.
    prepare: Callable[[np.ndarray], None] | None = None
    simulated: bool = False  # on simulated time (the twin, a dry run in process): nothing waits on the wall clock


def calibrated_joint_map(jmap: JointMap, offsets_rad: tuple[float, ...]) -> JointMap:
    """Fold calibrated zero offsets (reading minus true angle, rad) into the map's tick offsets.

    q = dir (ticks - 512 - off) tick, so subtracting d rad from every reading is off += dir d / tick.
    """
    joints = tuple(
        replace(j, zero_offset_ticks=j.zero_offset_ticks + round(j.direction * d / AX18_TICK_RAD)) for j, d in zip(jmap.joints, offsets_rad)
    )
    return replace(jmap, joints=joints)


@contextlib.contextmanager
def open_twin(morphology_name: str, gui: bool = False, physics: TwinPhysics = TwinPhysics()) -> Iterator[Rig]:
    """The PyBullet twin (with ``physics``: the session's twin) behind the same runner: simulated time, ground-truth odometry."""
    twin = TwinRobot(morphology(morphology_name), physics, gui=gui)
    try:
        yield Rig(robot=twin, odometer=twin.odometer, truth=twin.odometer, prepare=twin.reset, simulated=True)
    finally:
        twin.close()


@contextlib.contextmanager
def open_hardware(cfg: Config, port: str | None = None, calibration_text: str | None = None) -> Iterator[Rig]:
    """The rig from ``[rig]``: the servo bus and the hub sensors, closed on the way out.

    ``calibration_text``: the calibration a session journaled (a resumed session uses its
    own copy, wherever it is run from); None reads ``[rig].calibration``.
    """
    rig = cfg.rig
    port = port or rig.port
    if not port:
        raise ConfigError("[rig].port: the servo bus's serial port is needed (e.g. port = \"/dev/ttyUSB0\", or --port)")
    if not rig.encoder_port and not rig.camera:
        raise ConfigError("[rig]: no hub sensor: set encoder_port and/or camera, so trials can be measured")
    require_port(port, "servo bus", "[rig].port")
    stand_in = linked_morphology(port)
    if stand_in is not None and stand_in != cfg.session.morphology:  # static and active both have six servos: nothing else would tell
        raise ConfigError(
            f"[rig].port {port} is a virtual rig of the {stand_in} robot, the session is for the {cfg.session.morphology} robot",
            f"start  hilgait virtual-bus --morphology {cfg.session.morphology} --link {Path(port).parent}  or set [rig].morphology = \"{stand_in}\"",
        )
    if rig.encoder_port:
        require_port(rig.encoder_port, "hub encoder", "[rig].encoder_port")
    morph = morphology(cfg.session.morphology)
    if calibration_text:
        cal = calibration_from_text(calibration_text, f"the session's copy of {rig.calibration or 'the calibration'}")
    else:
        cal = load_calibration(rig.calibration) if rig.calibration else Calibration()
    jmap = load_joint_map(rig.joint_map) if rig.joint_map else default_joint_map(morph)
    if cal.joints is not None:
        if cal.joints.names != morph.joint_names:
            raise ConfigError(f"{rig.calibration}: [joints] calibrates {list(cal.joints.names)}, the {morph.name} robot has {list(morph.joint_names)}")
        jmap = calibrated_joint_map(jmap, cal.joints.offsets)
    with contextlib.ExitStack() as stack:
        encoder = camera = None
        if rig.encoder_port:
            if cal.hub.counts_per_lap is None:
                raise ConfigError(
                    f"{rig.calibration or 'calibration'}: [hub] counts_per_lap is unknown: run `hilgait calibrate hub --encoder {rig.encoder_port}`"
                )
            encoder = stack.enter_context(HubEncoder(rig.encoder_port, cal.hub.counts_per_lap, cal.hub.path_radius))
        if rig.camera:
            camera = stack.enter_context(_camera_feed(rig.camera, cal))
        robot = DynamixelRobot(port, morph, jmap, baud=rig.baud, safety=cfg.safety, margin_ms=rig.reply_margin_ms)
        yield Rig(robot=robot, odometer=FusedOdometer(encoder=encoder, camera=camera))


@contextlib.contextmanager
def _camera_feed(source: str, cal: Calibration) -> Iterator[CameraFeed]:
    feed = CameraFeed(MarkerTracker(cal.require_camera(), cal.marker), VideoSource(int(source) if source.isdigit() else source), cal.hub.path_radius)
    feed.start()
    try:
        yield feed
    finally:
        feed.stop()


@contextlib.contextmanager
def open_dry_run(
    morphology_name: str, faults: Faults = DRY_RUN_FAULTS, policy: SafetyPolicy = SafetyPolicy(), camera: bool = True, reality: Reality = TwinPhysics(),
    realtime: bool = False, lifted: bool = False,
) -> Iterator[Rig]:
    """The hardware path against the twin: real SDK, reader, tracker and filter; virtual servos, encoder and camera.

    ``reality``: the virtual rig's own physics (``--reality FILE``), whatever twin the session's optimizer uses.
    ``realtime``: the rig process on ptys in wall time, instead of the in-process rig on simulated time.
    ``lifted``: the rig in the bench's world (lifted off the floor, the hub locked: ``twin record --bench``).
    """
    if realtime:
        with _realtime_dry_run(morphology_name, faults, policy, camera, reality, lifted) as rig:
            yield rig
        return
    morph = morphology(morphology_name)
    with contextlib.ExitStack() as stack:
        sim = stack.enter_context(SimRig(morph.name, faults, reality, lifted=lifted))
        encoder = stack.enter_context(
            HubEncoder(sim.encoder.port, ENCODER_COUNTS_PER_LAP, morph.hub_radius, clock=sim.clock, opener=sim.encoder.opener)
        )
        feed = None
        if camera:
            cam_cal, marker_cal = _dry_run_calibration()
            feed = CameraFeed(MarkerTracker(cam_cal, marker_cal), sim.frames(faults.lost_frames, faults.seed), morph.hub_radius, clock=sim.clock)
            sim.every_frame(feed.step)  # the camera loop, in lockstep with the frames: no thread
        robot = DynamixelRobot(sim.port, morph, safety=policy, clock=sim.clock)
        next_trial = (lambda q0: sim.new_trial()) if is_varying_reality(reality) else None
        yield Rig(
            robot=robot, odometer=FusedOdometer(encoder=encoder, camera=feed, clock=sim.clock), truth=sim.odometer(), handle=sim, prepare=next_trial,
            simulated=True,
        )


@contextlib.contextmanager
def _realtime_dry_run(morphology_name: str, faults: Faults, policy: SafetyPolicy, camera: bool, reality: Reality, lifted: bool = False) -> Iterator[Rig]:
    morph = morphology(morphology_name)
    with contextlib.ExitStack() as stack:
        handle = stack.enter_context(
            start_rig(
                morph.name, faults=faults, attachments=[encoder_spec(ENCODER_COUNTS_PER_LAP, faults.encoder_dropouts, faults.seed)], physics=reality,
                lifted=lifted,
            )
        )
        encoder = stack.enter_context(HubEncoder(handle.attachments[0]["port"], ENCODER_COUNTS_PER_LAP, morph.hub_radius))
        feed = None
        if camera:
            cam_cal, marker_cal = _dry_run_calibration()
            frames = SyntheticCamera(_paced_truth(handle, CAMERA_FPS), drop=faults.lost_frames, seed=faults.seed)
            feed = CameraFeed(MarkerTracker(cam_cal, marker_cal), frames, morph.hub_radius)
            feed.start()
            stack.callback(feed.stop)
        # A dry run shares 2 cores with physics, the camera and the SDK's busy-waits: allow a late reply.
        robot = DynamixelRobot(handle.port, morph, safety=policy, margin_ms=20.0)
        next_trial = (lambda q0: handle.new_trial()) if is_varying_reality(reality) else None
        yield Rig(robot=robot, odometer=FusedOdometer(encoder=encoder, camera=feed), truth=handle.odometer(), handle=handle, prepare=next_trial)


@functools.cache
def _dry_run_calibration() -> tuple[CameraCal, MarkerCal]:
    """The synthetic camera's calibration, as a user would fit it (1.5 s of rendering and fitting): the same every time, so made once."""
    return synthetic_calibration()


def _paced_truth(handle: RigHandle, fps: float) -> Callable[[], tuple[float, float, float] | None]:
    """The rig's (t, yaw, pitch) once per frame period: a camera exposing at ``fps``."""
    state = {"next": time.monotonic()}

    def truth() -> tuple[float, float, float] | None:
        state["next"] += 1.0 / fps
        delay = state["next"] - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            state["next"] = time.monotonic()  # fell behind: do not burst
        try:
            s = handle.truth()
        except (OSError, EOFError, RuntimeError):
            return None  # the rig is gone: the camera's stream ends
        return (s.t, s.yaw, s.pitch) if math.isfinite(s.yaw) else None

    return truth
