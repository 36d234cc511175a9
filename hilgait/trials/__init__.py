"""Trials and sessions, in four layers (docs/architecture.md):

- ``trial/``: one trial: its plan, the sync and asyncio loops, the result
  (Eq. 2) and typed outcomes; used by ``sim_twin`` and everything above;
- ``session/``: the evolution loop, the journal, the one settings schema, resume;
- ``evaluation/``: who walks the genomes: the twin (serial, pool, Ray) or the rig;
- ``app/``: the wiring the commands call: assembling hardware, dry run or twin,
  the live view, reports and plots.
"""
