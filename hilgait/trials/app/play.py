"""Walk one gait on the twin or the robot and print distance, speed and fitness (``hilgait play``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hilgait.errors import UserError
from hilgait.gait.genome import default_genome, parse_genome
from hilgait.morphology import Morphology, morphology
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.errors import RobotError
from hilgait.robot.interface import HubReading, JointState
from hilgait.robot.jointmap import load_joint_map
from hilgait.robot.latency import latency_advice
from hilgait.sim_twin.evaluate import TwinEvaluator
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trial.loop import run_trial
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import TrialResult
from hilgait.trials.app.bus import check_baud
from hilgait.trials.app.physics_files import read_one_twin


def format_result(name: str, r: TrialResult) -> str:
    return (
        f"{name:7s} distance {r.distance:7.3f} m   speed {r.speed:6.3f} m/s   fitness {r.fitness:8.2f}"
        f"   joint travel {r.joint_travel:6.1f} rad   clamped {r.clamped}"
    )


class _NoHub:
    """No hub sensor: the hub stays at 0, so distance is not measured (and said so)."""

    def read(self) -> HubReading:
        return HubReading(t=0.0, angle=0.0, arc=0.0, sigma=math.inf)


class _Tracking:
    """Records commanded and measured joint angles around a robot, for the tracking error."""

    def __init__(self, robot) -> None:  # noqa: ANN001
        self.robot = robot
        self.sent: list[np.ndarray] = []
        self.seen: list[np.ndarray] = []
        self.started: list[float] = []  # s, when each tick's read began
        self.morphology, self.clock = robot.morphology, robot.clock

    def read(self) -> JointState:
        self.started.append(self.clock.now())
        state = self.robot.read()
        self.seen.append(state.position)
        return state

    def timing(self, tick_hz: float) -> str:
        """The achieved tick lateness (p50/p99 against the first tick's grid) and each servo's position read rate: no silent slowdowns."""
        t = np.asarray(self.started)
        late = np.abs(t - (t[0] + np.arange(len(t)) / tick_hz)) * 1e3
        span = max(t[-1] - t[0], 1e-9)
        hz = np.isfinite(np.array(self.seen)).sum(axis=0) / span
        slipped = span > 1.2 * (len(t) - 1) / tick_hz
        return (
            f"timing: tick lateness p50 {np.percentile(late, 50):.1f} ms, p99 {np.percentile(late, 99):.1f} ms; "
            f"position reads per servo {hz.min():.0f}-{hz.max():.0f} Hz"
            + ("; the gait's timing SLIPPED (the bus or host is too slow: run `hilgait doctor`)" if slipped else "")
        )

    def write(self, targets: np.ndarray) -> None:
        self.sent.append(np.clip(targets, self.robot.joint_map.lower, self.robot.joint_map.upper))
        self.robot.write(targets)

    def error(self) -> tuple[float, float]:
        err = np.array(self.seen[1:]) - np.array(self.sent[: len(self.seen) - 1])
        return float(np.sqrt(np.nanmean(err**2))), float(np.nanmax(np.abs(err)))  # NaN: a joint the bus did not read that tick


def play(
    morphology_name: str, genome_text: str | None, periods: int, warmup: int, robot: str = "twin",
    port: str | None = None, baud: int = 1_000_000, joint_map: str | None = None, gui: bool = False, twin: Path | None = None,
) -> int:
    """``hilgait play``: walk one gait (the default, or ``genome_text``) on the twin (``twin``: its physics file) or the robot; print the result."""
    if robot == "dynamixel":
        check_baud(baud)
        if twin is not None:
            raise UserError("--twin is the twin's physics: it goes with --robot twin, not the robot")
    physics = read_one_twin(twin, "--twin", morphologies=(morphology_name,)) if twin is not None else TwinPhysics()
    morph = morphology(morphology_name)
    genome = parse_genome(genome_text, morph) if genome_text else default_genome(morph)
    config = TrialConfig(periods=periods, warmup_periods=warmup)
    if robot == "dynamixel":
        return _run_dynamixel(port, baud, joint_map, morph, genome, config)
    evaluator = TwinEvaluator(morph.name, config, gui=gui, physics=physics)
    try:
        print(format_result(morph.name, evaluator(genome)))
    finally:
        evaluator.close()
    return 0


def _run_dynamixel(port: str | None, baud: int, joint_map: str | None, morph: Morphology, genome: np.ndarray, config: TrialConfig) -> int:
    if not port:
        raise UserError("--robot dynamixel needs --port PORT (e.g. /dev/ttyUSB0, or the port `hilgait virtual-bus` prints)")
    advice = latency_advice(port)
    if advice:
        print(f"warning: {advice}")
    jmap = load_joint_map(joint_map) if joint_map else None
    robot = DynamixelRobot(port, morph, jmap, baud=baud)
    tracked = _Tracking(robot)
    try:
        with robot:
            run_trial(tracked, _NoHub(), genome, config)  # type: ignore[arg-type]
            health = robot.telemetry()
    except RobotError as exc:
        raise UserError(str(exc)) from None
    rms, worst = tracked.error()
    print(
        f"{morph.name:7s} distance unmeasured (no hub sensor on this path)   joint tracking RMS {np.degrees(rms):5.2f} deg"
        f"   worst {np.degrees(worst):5.1f} deg   hottest servo {health.temperature_c.max():.0f} C   supply {health.voltage_v.min():.1f} V"
    )
    print(tracked.timing(config.tick_hz))
    return 0
