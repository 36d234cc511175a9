"""``hilgait twin record --bench``: the servo bench on the robot (lifted, hub locked), on the virtual rig, or on a reality in process.

The design and the log are the trial layer's (``trial.bench``); here
are the robots it drives: ``DriverBench`` (the Dynamixel driver: on the robot,
or in a dry run on the virtual rig in the bench's lifted world, the real SDK
and bus in between) and ``SimulatedBench`` (a simulated robot in process: the
fast path a benchmark records the outside rig's bench with). Each trial's log
is written as ``<out>/bench-<n>.npz`` (the session sidecar format, atomically)
once the trial has finished; torque goes off after every trial and on every
way out.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from hilgait.clock import Clock
from hilgait.errors import UserError
from hilgait.morphology import AX18_STALL_TORQUE_NM, Morphology, morphology
from hilgait.robot.ax18 import moving_speed_raw
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.interface import JointState, Odometer
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.reality import Reality, SimulatedRobot, build_robot
from hilgait.trial.bench import BenchTrial, bench_design, run_bench_trial
from hilgait.trial.log import TrialRecord, save_npz
from hilgait.trials.app.hardware import open_dry_run, open_hardware
from hilgait.trials.app.physics_files import read_reality
from hilgait.trials.session.config import merged_config

QUICK: dict[str, tuple[float, ...]] = {"amplitudes_deg": (10.0,), "speeds_rad_s": (math.inf,), "torque_fractions": (1.0, 0.5)}  # --quick: a rehearsal


class SimulatedBench:
    """A simulated robot (twin or outside rig, built lifted) as a ``BenchRobot``: limits are its servos' own registers."""

    def __init__(self, robot: SimulatedRobot) -> None:
        self._robot = robot

    @property
    def morphology(self) -> Morphology:
        return self._robot.morphology

    @property
    def clock(self) -> Clock:
        return self._robot.clock

    @contextlib.contextmanager
    def limited(self, torque_limit_nm: float, speed_limit_rad_s: float) -> Iterator[None]:
        r = self._robot
        try:
            r.command(r.read().position, enabled=True, torque_limit=torque_limit_nm, speed_limit=speed_limit_rad_s)
            yield
        finally:
            r.torque_off()

    def read(self) -> JointState:
        return self._robot.read()

    def loads(self, since: float) -> np.ndarray:
        return np.full(len(self._robot.morphology.joint_names), np.nan)  # read() reports every load already

    def write(self, targets: np.ndarray) -> None:
        self._robot.write(targets)


class DriverBench:
    """The Dynamixel driver as a ``BenchRobot``: each block writes its torque limit and moving speed (``configure``) and
    turns torque on; its exit turns torque off (the driver's own exit: confirmed, or an error naming the bus)."""

    def __init__(self, robot: DynamixelRobot) -> None:
        self._robot = robot

    @property
    def morphology(self) -> Morphology:
        return self._robot.morphology

    @property
    def clock(self) -> Clock:
        return self._robot.clock

    @contextlib.contextmanager
    def limited(self, torque_limit_nm: float, speed_limit_rad_s: float) -> Iterator[None]:
        r = self._robot
        raw = int(min(1023, max(1, round(torque_limit_nm / AX18_STALL_TORQUE_NM * 1023))))
        r.use_config(replace(r.config, torque_limit=raw, moving_speed=0 if math.isinf(speed_limit_rad_s) else moving_speed_raw(speed_limit_rad_s)))
        with r:
            yield

    def read(self) -> JointState:
        return self._robot.read()

    def loads(self, since: float) -> np.ndarray:
        """The loads the driver's health round robin read in this tick (one servo a tick)."""
        tel = self._robot.latest_telemetry()
        if tel.sampled_t is None:
            return np.full(len(tel.load_nm), np.nan)
        return np.where(tel.sampled_t >= since, tel.load_nm, np.nan)

    def write(self, targets: np.ndarray) -> None:
        self._robot.write(targets)


def bench_logs(
    robot: SimulatedBench | DriverBench, odometer: Odometer, trials: list[BenchTrial], out: Path, done: Callable[[int], None] | None = None,
) -> list[Path]:
    """Walk every bench trial, writing each one's log as it finishes; the paths written."""
    paths = []
    for n, trial in enumerate(trials):
        rec = run_bench_trial(robot, odometer, trial)
        path = out / f"bench-{n:03d}.npz"
        save_npz(rec.with_header(source={"robot": "bench", "trial": n}), path)
        paths.append(path)
        if done is not None:
            done(n)
    return paths


def simulated_bench(morph: Morphology, reality: Reality, trials: list[BenchTrial]) -> list[TrialRecord]:
    """The bench on a reality in process (lifted), without files: the fast path for benchmarks and tests."""
    robot = build_robot(morph, reality, lifted=True)
    try:
        bench = SimulatedBench(robot)
        robot.reset(trials[0].goals[0] if trials else None)
        return [run_bench_trial(bench, robot.odometer, t) for t in trials]
    finally:
        robot.close()


def record_bench(
    config: Path | None, port: str | None, out: Path | None, dry_run: bool, reality: Path | None, morphology_name: str | None, quick: bool = False,
) -> int:
    """``twin record --bench``: the bench design on the robot (lifted, hub locked) or, ``dry_run``, on the virtual rig lifted."""
    if not dry_run and config is None:
        raise UserError("twin record --bench drives the robot: give --config rig.toml", "or rehearse it on the virtual rig with --dry-run")
    cfg = merged_config(config, None, {"morphology": morphology_name} if morphology_name else {}, None)
    morph = morphology(cfg.session.morphology)
    trials = bench_design(morph, QUICK["amplitudes_deg"], QUICK["speeds_rad_s"], QUICK["torque_fractions"]) if quick else bench_design(morph)
    folder = out if out is not None else Path("logs") / f"{time.strftime('%Y%m%d-%H%M%S')}-bench-{morph.name}"
    if folder.exists() and any(folder.iterdir()):
        raise UserError(f"--out {folder}: the folder exists and is not empty", "give a new folder for the bench logs")
    folder.mkdir(parents=True, exist_ok=True)
    minutes = sum(t.duration_s + 1.5 for t in trials) / 60.0
    where = "the virtual rig (lifted, hub locked)" if dry_run else "the robot: lift it clear of the floor and lock the hub first (docs/twin.md)"
    print(f"bench: {len(trials)} trials of the {morph.name} robot's {len(morph.joint_names)} joints, ~{minutes:.1f} min of servo time, on {where}")
    started = time.monotonic()
    done = lambda n: print(f"  bench trial {n + 1}/{len(trials)} logged", flush=True)  # noqa: E731
    if dry_run:
        rig_physics = read_reality(reality, "--reality") if reality is not None else TwinPhysics()
        with open_dry_run(morph.name, camera=False, reality=rig_physics, lifted=True, policy=cfg.safety) as rig:
            assert isinstance(rig.robot, DynamixelRobot)
            paths = bench_logs(DriverBench(rig.robot), rig.odometer, trials, folder, done)
    else:
        if reality is not None:
            raise UserError("--reality is the virtual rig's physics: only with --dry-run")
        with open_hardware(cfg, port) as rig:
            assert isinstance(rig.robot, DynamixelRobot)
            paths = bench_logs(DriverBench(rig.robot), rig.odometer, trials, folder, done)
    print(f"{len(paths)} bench logs written to {folder} in {time.monotonic() - started:.0f} s; fit the servo with "
          f"`hilgait twin fit {folder} --out servo.toml --params <the servo's constants>` (docs/twin.md)")
    return 0
