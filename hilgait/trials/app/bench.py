"""``hilgait bench twin``: the twin's measured speed per morphology, printed (docs/benchmarks.md records the numbers)."""

from __future__ import annotations

from pathlib import Path

from hilgait.errors import UserError
from hilgait.morphology import MORPHOLOGIES
from hilgait.sim_twin.bench import measure
from hilgait.sim_twin.physics import TwinPhysics, describe_physics
from hilgait.trials.app.physics_files import read_one_twin


def bench_twin(twin: Path | None, repeats: int) -> int:
    """Evaluations per second, real-time factor and the physics' share, best of ``repeats`` interleaved runs."""
    if repeats < 1:
        raise UserError(f"--repeats must be >= 1, got {repeats}")
    physics = read_one_twin(twin, "--twin") if twin is not None else TwinPhysics()
    print(f"twin speed, one core, 14 s simulated per evaluation (2 warm-up + 12 scored periods); {describe_physics(physics)}")
    print(f"{'morphology':10s} {'evals/s':>8s} {'x real time':>12s} {'physics share':>14s} {'loop steps/s':>13s} {'raw steps/s':>12s}")
    for name in MORPHOLOGIES:
        s = measure(name, repeats=repeats, physics=physics)
        print(
            f"{s.morphology:10s} {s.evals_per_s:8.2f} {s.real_time_factor:12.1f} {s.physics_share:14.3f}"
            f" {s.loop_steps_per_s:13.0f} {s.raw_steps_per_s:12.0f}"
        )
    return 0
