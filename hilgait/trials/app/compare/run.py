"""``hilgait compare``'s entry: compare, write every file into ``--out``, print Table 4 and the statistics."""

from __future__ import annotations

import csv
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hilgait.errors import UserError
from hilgait.trials.app.compare.comparison import Comparison, compare
from hilgait.trials.app.compare.markdown import markdown
from hilgait.trials.app.compare.plots import write_plots
from hilgait.trials.app.compare.rigs import rig_effects, rig_lines, rig_rows
from hilgait.trials.app.compare.sessions import expand, short_name
from hilgait.trials.app.compare.tables import tables, write_csvs
from hilgait.trials.session.journal import Journal

BY_RIG = "rig"  # --by rig: a fleet session's rigs side by side, not sessions grouped


def write_comparison(c: Comparison, out: Path) -> dict[str, Path]:
    """Every file of the comparison into ``out`` (created); compare.md last, listing the others."""
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file", "give a folder for the comparison's tables and plots")
    out.mkdir(parents=True, exist_ok=True)
    t = tables(c)
    files = write_csvs(t, out)
    files.update(write_plots(c, out))
    md = out / "compare.md"
    md.write_text(markdown(c, t, files))
    return {"compare.md": md, **files}


def run_compare(paths: Sequence[Path], out: Path | None = None, by: str = "morphology", allow_mixed: bool = False) -> int:
    """``hilgait compare``: compare, write the files, print Table 4 and the statistics; ``by="rig"``: each session's rigs
    side by side (``rigs.csv``: the reference gait's and the shared candidates' speeds per rig, with intervals)."""
    if by == BY_RIG:
        return _by_rig(paths, out)
    c = compare(paths, by, allow_mixed)
    out = out or Path(f"compare-{time.strftime('%Y%m%d-%H%M%S')}")
    files = write_comparison(c, out)
    text = files["compare.md"].read_text()
    start = text.index("## Table 4")
    stop = text.index("## Table 3")
    stats_start = text.index("## Statistics")
    print(text[start:stop] + text[stats_start : text.index("## Twin predictions")].rstrip())
    print(f"\ncomparison: {files['compare.md']}\nfiles: {', '.join(p.name for k, p in files.items() if k != 'compare.md')} in {out}")
    return 0


def _by_rig(paths: Sequence[Path], out: Path | None) -> int:
    rows: list[dict[str, Any]] = []
    for folder in expand(paths):
        with Journal.open(folder) as journal:
            effects = rig_effects(journal)
        if len(effects) < 2:
            raise UserError(
                f"{folder}: its walks name {len(effects)} rig{'s' if len(effects) != 1 else ''}",
                "compare --by rig reads sessions over several rigs (evolve --rigs, dry-run --rigs)",
            )
        print(f"{folder}:")
        for line in rig_lines(effects):
            print(f"  {line}")
        rows += rig_rows(short_name(folder), effects)
    out = out or Path(f"compare-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "rigs.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"\nfiles: rigs.csv in {out}")
    return 0
