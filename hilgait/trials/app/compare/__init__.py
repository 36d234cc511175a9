"""Sessions side by side: which morphology walks fastest on this robot, and how sure we are (the paper's Tables 3 and 4).

``hilgait compare SESSION...`` reads rig, dry-run and twin sessions (a study
folder stands for the sessions in it), groups them (by morphology, or by
optimizer, seed or what walked the trials) and writes, into ``--out``,
``compare.md`` (every table as Markdown a paper can cite), the CSV files of
``tables`` (Table 4, sessions, walks, Table 3, statistics, predictions) and
two plots (``best_so_far.png``, ``rewalk_spread.png``). Nothing is written
when a comparison is refused. The choices the paper is silent on (which walks
stand for a session's best, the unit compared, trial time, the statistics)
are in the docstrings of the modules that make them, and in docs/operator.md.

- ``sessions``: one session as its journal tells it (``read_session``);
- ``comparison``: the sessions grouped, the unit compared, the refusals (``compare``);
- ``stats``: bootstrap intervals, the Mann-Whitney test, power (pure functions over arrays);
- ``tables``: every table as row dicts, and the CSV files from them;
- ``markdown``: compare.md from the same rows; ``plots``: the two figures;
- ``run``: the command's entry (``run_compare``).
"""

from hilgait.trials.app.compare.comparison import GROUP_KEYS, compare
from hilgait.trials.app.compare.run import run_compare, write_comparison

__all__ = ["GROUP_KEYS", "compare", "run_compare", "write_comparison"]
