"""``hilgait play``: walk one gait on the twin or on the robot and print its result.

On the robot (``--robot dynamixel --port PORT``) the gait runs through the same
trial loop as on the twin. There is no hub sensor in this path yet, so distance
and fitness are reported as unmeasured; what is measured is joint tracking
(RMS and worst |measured - commanded| one tick later) and servo health.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from hilgait.gait.genome import default_genome, parse_genome
from hilgait.morphology import MORPHOLOGIES, morphology
from hilgait.robot.interface import HubReading, JointState
from hilgait.trials.trial import TrialConfig, TrialResult


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="walk one gait and print distance, speed and fitness")
    p.add_argument("--robot", choices=["twin", "dynamixel"], default="twin", help="where to walk (default: the PyBullet twin)")
    p.add_argument("--port", help="serial port of the servo bus (with --robot dynamixel), e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=1_000_000, help="bus baud rate (default 1000000)")
    p.add_argument("--joint-map", help="joint map JSON (default: IDs 1..6 = left hip/knee/ankle, right hip/knee/ankle)")
    p.add_argument("--morphology", choices=MORPHOLOGIES, default="active")
    p.add_argument("--genome", help="comma-separated genes in [0, 1] (default: a hand-made gait)")
    p.add_argument("--periods", type=int, default=12, help="scored gait periods (default 12)")
    p.add_argument("--warmup", type=int, default=2, help="unscored warm-up periods (default 2)")
    p.add_argument("--gui", action="store_true", help="open PyBullet's window to watch the twin")
    p.set_defaults(func=run)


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
        self.robot, self.sent, self.seen = robot, [], []
        self.morphology, self.clock = robot.morphology, robot.clock

    def read(self) -> JointState:
        state = self.robot.read()
        self.seen.append(state.position)
        return state

    def write(self, targets: np.ndarray) -> None:
        self.sent.append(np.clip(targets, self.robot.joint_map.lower, self.robot.joint_map.upper))
        self.robot.write(targets)

    def error(self) -> tuple[float, float]:
        err = np.array(self.seen[1:]) - np.array(self.sent[: len(self.seen) - 1])
        return float(np.sqrt((err**2).mean())), float(np.abs(err).max())


def run(args: argparse.Namespace) -> int:
    morph = morphology(args.morphology)
    genome = parse_genome(args.genome, morph) if args.genome else default_genome(morph)
    config = TrialConfig(periods=args.periods, warmup_periods=args.warmup)
    if args.robot == "dynamixel":
        return _run_dynamixel(args, morph, genome, config)
    from hilgait.sim_twin.evaluate import TwinEvaluator

    evaluator = TwinEvaluator(morph.name, config, gui=args.gui)
    try:
        print(format_result(morph.name, evaluator(genome)))
    finally:
        evaluator.close()
    return 0


def _run_dynamixel(args: argparse.Namespace, morph, genome: np.ndarray, config: TrialConfig) -> int:  # noqa: ANN001
    from hilgait.cli import UserError
    from hilgait.robot.dynamixel import DynamixelRobot
    from hilgait.robot.faults import RobotError
    from hilgait.robot.jointmap import load_joint_map
    from hilgait.robot.latency import latency_advice
    from hilgait.trials.trial import run_trial

    if not args.port:
        raise UserError("--robot dynamixel needs --port PORT (e.g. /dev/ttyUSB0, or the port `hilgait virtual-bus` prints)")
    advice = latency_advice(args.port)
    if advice:
        print(f"warning: {advice}")
    jmap = load_joint_map(args.joint_map) if args.joint_map else None
    robot = DynamixelRobot(args.port, morph, jmap, baud=args.baud)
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
    return 0
