"""``hilgait twin record | fit | export-logs``: collect trial logs on the rig, fit the twin to them, share them.

* ``record``: a session that walks a fixed, space-filling design of gaits (a
  seeded Latin hypercube over the genome, default 30) through the normal
  on-robot path (``SessionSpec.rig``: random search whose first and only
  generation is the design, injected as a warm start is), so every trial is
  journaled and logged; then the best ``rewalk`` gaits walk once more, which
  gives the fit the rig's own repeatability. ``--dry-run`` rehearses it on the
  virtual rig.
* ``fit``: ``hilgait.sim_twin.fit`` on the logs given, with a progress bar;
  the twin file is written (atomically) only when the fit has finished, and
  only when the fitted twin predicts the held-out gaits at least as well as
  the twin it started from (else refused, naming both losses, unless ``force``).
* ``export-logs``: a session's sidecar logs in the exchange format (CSV + JSON
  header per trial, docs/trial-logs.md).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from hilgait.errors import UserError
from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.fit import FitError, FitSpec, collect_logs, fit, format_report, load_logs
from hilgait.sim_twin.fit.spec import AX18_PARAMS, BODY_PARAMS
from hilgait.sim_twin.physics import PhysicsError, TwinPhysics, save_physics
from hilgait.trial.bench import is_bench
from hilgait.trial.log import TrialRecord, export_record, load_npz
from hilgait.trials.app.onrobot import Design
from hilgait.trials.app.physics_files import check_fitted_on, read_physics
from hilgait.trials.app.session import SessionSpec, launch
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.settings import SessionSettings

RECORD_GAITS = 30
RECORD_REWALK = 10


def design(gaits: int, seed: int) -> Design:
    """The record session's genomes: a Latin hypercube of ``gaits`` points over the morphology's genome, seeded."""

    def genomes(s: SessionSettings) -> tuple[tuple[float, ...], ...]:
        x = latin_hypercube(gaits, genome_length(morphology(s.morphology)), np.random.default_rng(seed))
        return tuple(tuple(float(v) for v in row) for row in x)

    return genomes


def record(
    config: Path | None, gaits: int, rewalk: int, seed: int | None, port: str | None, out: Path | None, live: bool, dry_run: bool, given: dict[str, Any],
    twin: Path | None = None, reality: Path | None = None,
) -> int:
    """Walk the design on the rig (or, ``dry_run``, the virtual rig), journaled and logged like any session."""
    if gaits < 2:
        raise UserError(f"--gaits must be >= 2, got {gaits}")
    if not 0 <= rewalk <= gaits:
        raise UserError(f"--rewalk-top must be in 0 .. --gaits ({gaits}), got {rewalk}")
    flags = {**given, "optimizer": "random", "pop": gaits, "gens": 1, "rewalk": 1 if rewalk else 0, "rewalk_top": max(rewalk, 1)}
    if seed is not None:
        flags["seed"] = seed
    lhs = design(gaits, 1 if seed is None else seed)
    if dry_run:
        return launch(SessionSpec.dry_run(config, flags, "", out, twin, reality, design=lhs), live)
    if config is None:
        raise UserError("twin record walks the robot: give --config rig.toml", "or rehearse it on the virtual rig with --dry-run")
    return launch(SessionSpec.rig(config, {**flags, "robot": "dynamixel"}, port, out, twin, design=lhs), live)


def export_logs(session: Path, out: Path) -> int:
    """Write every logged trial of ``session`` as ``<out>/<name>.csv`` + ``.json`` (the exchange format)."""
    with Journal.open(session) as journal:
        paths = journal.log_paths(valid_only=False)
    if not paths:
        raise UserError(f"{session}: no trial logs (sessions log rig, dry-run and reality trials; twin sessions do not)")
    total = 0
    for p in paths:
        rec = load_npz(p)
        for f in export_record(rec, out, p.stem):
            total += f.stat().st_size
    print(f"{len(paths)} trial logs of {session} written to {out} ({total / 1e6:.1f} MB: a .csv and a .json per trial; docs/trial-logs.md)")
    return 0


class _Bar:
    """The fit's rich progress bar, one task per stage."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.task: TaskID | None = None

    def start(self, what: str, total: int) -> None:
        if self.task is not None:
            self.progress.update(self.task, visible=False)
        self.task = self.progress.add_task(what, total=total)

    def advance(self, n: int = 1) -> None:
        if self.task is not None:
            self.progress.advance(self.task, n)


# what a servo bench identifies: the servo law's constants, its gear's dry friction and its back-EMF (walking fits leave the friction
# out by default: inside a walking log it trades off against the body and the floor)
BENCH_PARAMS = (*AX18_PARAMS, "ax18.gear_coulomb_nm", "servo_model.damping_nm_s")


def fit_stages(records: list[TrialRecord], spec: FitSpec) -> list[tuple[str, list[int], FitSpec]]:
    """The fit's stages: (what, record indices, spec). Walking logs alone: one fit as asked. Bench logs alone: the servo's
    constants (``BENCH_PARAMS`` unless --params). Both: the servo on the bench first, where the body and the floor cannot
    trade off against it, then the rest (--params' other keys, default the body's) on the walks with that servo fixed."""
    bench = [i for i, r in enumerate(records) if is_bench(r)]
    walk = [i for i, r in enumerate(records) if not is_bench(r)]
    if not bench:
        return [("walking logs", walk, spec)]
    servo = BENCH_PARAMS if spec.params is None else tuple(p for p in spec.params if p in BENCH_PARAMS or p.startswith(("ax18.", "stiff.")))
    if not walk:
        if spec.calibrate:
            raise FitError("--calibrate: bench logs walk no gait, so there are no held-out speeds to widen the ensemble on",
                           "give walking logs too (twin fit BENCH WALK --calibrate), or leave --calibrate out")
        return [("the servo on the bench", bench, replace(spec, params=servo or spec.params))]
    rest = BODY_PARAMS if spec.params is None else tuple(p for p in spec.params if p not in servo)
    if not servo or not rest:
        raise FitError(
            f"--params {','.join(spec.params or ())}: bench and walking logs are fitted in two stages, the servo's constants on the bench, "
            "the rest on the walks: give some of each", f"e.g. --params {','.join(BENCH_PARAMS[:2])},{','.join(BODY_PARAMS)}, or leave --params out",
        )
    return [
        ("the servo on the bench", bench, replace(spec, params=servo, ensemble=0, calibrate=False)),
        ("the rest on the walks, the servo fixed", walk, replace(spec, params=rest)),
    ]


def check_base_morphology(base: TwinPhysics, path: Path, logged: str) -> None:
    """Refuse a ``--from`` twin whose robot's constants were fitted on another morphology than the logs' (its servos' alone carry over)."""
    try:
        note = check_fitted_on(base, logged, f"--from {path}")
    except PhysicsError as exc:
        raise FitError(
            f"{exc.message}; the logs are the {logged} robot's", f"give --from a twin fitted on the {logged} robot's logs, or leave --from out",
        ) from None
    if note:
        print(note)


def fit_twin(logs: list[Path], out: Path, flags: dict[str, Any], from_twin: Path | None = None, quiet: bool = False, force: bool = False) -> int:
    """``hilgait twin fit``: load and check every log (refused before any work), fit, print, then write ``out`` (a worse twin: ``force`` only).

    ``flags``: ``FitSpec``'s fields as given; ``from_twin``: the twin file to start from (``--from``; None: the default twin).
    """
    spec = FitSpec(**flags)
    base = read_physics(from_twin, "--from") if from_twin is not None else TwinPhysics()
    paths = collect_logs(logs)
    records, used, notes = load_logs(paths)
    if from_twin is not None:
        check_base_morphology(base, from_twin, records[0].morphology)
    if out.suffix != ".toml":
        raise UserError(f"--out {out}: the twin file must end in .toml")
    if not out.parent.is_dir():
        raise UserError(f"--out {out}: the folder {out.parent} does not exist")
    stages = fit_stages(records, spec)
    started = time.monotonic()
    start_name = "the default twin" if base == TwinPhysics() else "the --from twin it started from"
    try:
        columns = (TextColumn("{task.description}"), BarColumn(bar_width=16), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
        with Progress(*columns, disable=quiet) as bar:  # a 16-wide bar: the line fits 80 columns
            report = None
            for n, (what, which, stage_spec) in enumerate(stages):
                if report is not None:  # the next stage starts from the last one's twin, its servo law kept
                    base, start_name = report.physics, "the bench's servo twin it started from"
                    stage_spec = replace(stage_spec, servo=base.servo)
                    print(format_report(report))
                if len(stages) > 1:
                    print(f"stage {n + 1} of {len(stages)}: {what} ({len(which)} logs, --params {','.join(stage_spec.params or ())})")
                report = fit([records[i] for i in which], [str(used[i]) for i in which], stage_spec, base, _Bar(bar))
            assert report is not None
    except KeyboardInterrupt:
        print(f"interrupted after {time.monotonic() - started:.0f} s: nothing written ({out} is as it was)")
        raise
    report.notes.extend(notes)
    print(format_report(report))
    fitted, start = report.held_out_losses()
    worse = f"held-out loss {fitted:.3g} (fitted, {report.physics.servo} law) against {start:.3g} ({start_name})"
    if fitted > start and not force:
        raise FitError(
            f"the fitted twin predicts the held-out gaits worse than {start_name}: {worse}; nothing written to {out}",
            "keep the twin you have; or record more gaits, fit fewer --params or give more --evaluations; --force writes it anyway",
        )
    try:
        save_physics(report.physics, out)
    except OSError as exc:
        raise FitError(f"--out {out}: cannot write it ({exc.strerror})") from None
    if fitted > start:
        print(f"--force: written although it predicts the held-out gaits worse: {worse}")
    members = f", an ensemble of {len(report.physics.ensemble)} ({report.physics.ensemble_statistic})" if report.physics.ensemble else ""
    print(f"twin written to {out} (servo {report.physics.servo}{members}); use it with --twin {out}, or [twin] file = \"{out}\" in the rig config")
    return 0
