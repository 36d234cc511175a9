"""``hilgait compare``'s entry: compare, write every file into ``--out``, print Table 4 and the statistics."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from hilgait.errors import UserError
from hilgait.trials.app.compare.comparison import Comparison, compare
from hilgait.trials.app.compare.markdown import markdown
from hilgait.trials.app.compare.plots import write_plots
from hilgait.trials.app.compare.tables import tables, write_csvs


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
    """``hilgait compare``: compare, write the files, print Table 4 and the statistics."""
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
