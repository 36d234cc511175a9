"""Identify the twin from trial logs: CMA-ES over a few physical constants so that the twin, replaying each
logged trial's goals, walks as the rig did (``hilgait twin fit``).

- ``spec``: the constants a fit may search, their [0, 1] encoding, the flags (``FitSpec``);
- ``logs``: finding, loading and checking the logs, the split by genome, a fast logged reality;
- ``replay``: one log replayed on the twin, its loss, the process pool that replays many;
- ``search``: CMA-ES per servo law (the project's ``CMAES`` optimizer), validation, ``fit``;
- ``report``: held-out metrics, repeatability, twin.toml's ``[fit]`` provenance, the printed summary.
- ``spread``: an ensemble's members widened until the held-out speeds fall inside their range at the nominal rate.
"""

from hilgait.sim_twin.fit.logs import LoggedReality, collect_logs, load_logs, split_by_genome
from hilgait.sim_twin.fit.report import format_report
from hilgait.sim_twin.fit.search import fit
from hilgait.sim_twin.fit.spec import FitError, FitSpec, physics_value

__all__ = ["FitError", "FitSpec", "LoggedReality", "collect_logs", "fit", "format_report", "load_logs", "physics_value", "split_by_genome"]
