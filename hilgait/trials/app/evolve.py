"""Evolution on the twin: a session on the serial, pool or Ray backend, with a progress bar, journal, exports and plot."""

from __future__ import annotations

from pathlib import Path

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from hilgait.errors import UserError
from hilgait.optimizer import Optimizer
from hilgait.trial.outcome import Outcome
from hilgait.trials.app.export import export_session
from hilgait.trials.app.physics_files import session_physics
from hilgait.trials.app.prior import twin_prior
from hilgait.trials.evaluation.twin import make_evaluator
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import PRIOR, TrialError, run_session
from hilgait.trials.session.settings import SessionSettings


def twin_session(
    folder: Path, s: SessionSettings, workers: int | None = None, ray: str | None = None, show: bool = True, journal: Journal | None = None,
) -> tuple[Journal, Optimizer, dict[str, Path]]:
    """Run a new twin session in ``folder`` on ``s`` (its folder checked, its warm start read: a ``SessionSpec``'s), or
    resume ``journal`` (``s``: its settings); export at the end. Every twin session (``evolve``, ``demo``, ``study``'s
    runs) comes here through ``session.launch``.

    The twin walks the session's own physics (``s.twin_physics``, stored in the journal), and
    its trials are numbered by journal attempt, so a resumed session walks exactly what the
    uninterrupted one would have, with or without the twin file. The journal comes back open: the
    caller closes it (a resumed one is closed here if the session cannot start).
    """
    try:
        physics = session_physics(s, str(folder))
        first_trial = _walked(journal) + 1 if journal is not None else 1
        # a bad --workers: refused before a new session's folder exists
        evaluator = make_evaluator(s.morphology, s.trial_config(), workers, ray, physics, first_trial)
    except BaseException:
        if journal is not None:
            journal.close()
        raise
    if journal is None:
        try:
            meta = {PRIOR: twin_prior(s, workers, ray, show).to_json()} if s.prior == "twin" else None
            journal = Journal.create(folder, s, meta)
        except BaseException:
            evaluator.close()
            raise
    done_before = journal.count_trials()[0]
    gens = journal.generations()
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    try:
        with Progress(*columns, disable=not show, transient=False) as progress:
            task = progress.add_task(_describe(len(gens), s.gens, gens[-1] if gens else None), total=s.pop * s.gens, completed=done_before)

            def on_trial(g: int, slot: int, outcome: Outcome) -> None:
                progress.advance(task, 1 if outcome.valid else 0)

            def on_generation(g: int, stats: dict[str, float]) -> None:
                progress.update(task, description=_describe(g + 1, s.gens, stats))

            opt = run_session(journal, evaluator, on_trial, on_generation)
    except TrialError as exc:
        journal.close()
        raise UserError(f"{exc} (session {folder})") from None
    except KeyboardInterrupt:
        journal.close()
        print(f"interrupted: continue with  hilgait evolve --resume {folder}")
        raise
    finally:
        evaluator.close()
    return journal, opt, export_session(journal)


def _walked(journal: Journal) -> int:
    """The trials walked so far: every journaled attempt but a failed slot's final row (written, never walked)."""
    failed = sum(len(journal.failed_slots(g)) for g in range(len(journal.generations()) + 1))
    return sum(journal.count_trials()) - failed


def _describe(done: int, total: int, stats: dict[str, float] | None) -> str:
    if stats is None:
        return f"gen {done}/{total}"
    return f"gen {done}/{total}  best {stats['best']:8.2f}  mean {stats['mean']:8.2f}"
