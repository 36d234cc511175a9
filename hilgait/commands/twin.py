"""``hilgait twin record | fit | export-logs``: identify the twin from the rig's trial logs (docs/twin.md, docs/trial-logs.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hilgait.commands import check_workers
from hilgait.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("twin", help="identify the twin from trial logs: record a design on the rig, fit twin.toml, export logs")
    tsub = p.add_subparsers(dest="twin_command", required=True, metavar="ACTION")

    f = tsub.add_parser("fit", help="fit the twin's physics to trial logs with CMA-ES and validate it on held-out gaits")
    f.add_argument("logs", nargs="+", type=Path, help="session folders, exported log folders, or log files (.npz, or .json with its .csv)")
    f.add_argument("--out", type=Path, required=True, help="the twin file to write (twin.toml)")
    f.add_argument("--params", default=None, help="comma-separated dotted keys to fit (default: the servo law's constants, masses.body_scale, "
                   "contact.ground_friction, hub.yaw_coulomb_nm)")
    f.add_argument("--servo", choices=["stiff", "ax18", "both"], default="ax18", help="the servo law to fit; both: fit each, keep the better (default ax18)")
    f.add_argument("--evaluations", type=int, default=None, help="candidate twins per law (CMA-ES evaluations; default 120)")
    f.add_argument("--periods", type=int, default=None, help="scored periods replayed per training trial (default 4; validation replays all)")
    f.add_argument("--holdout", type=float, default=None, help="fraction of the gaits held out for validation (default 0.3, at least 3)")
    f.add_argument("--seed", type=int, default=None, help="CMA-ES and split seed (default 1)")
    f.add_argument("--from", dest="base", type=Path, default=None, metavar="TWIN", help="start from this twin file (default: the default twin)")
    f.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores; 1 = serial)")
    f.add_argument("--ensemble", type=int, default=None, metavar="K",
                   help="write K plausible twins ([[ensemble]], a bootstrap over the gaits; default 5; 0 = one twin)")
    f.add_argument("--calibrate", action="store_true", help="widen the ensemble's members (their offsets from the fit) until the held-out "
                   "gaits' measured speeds fall inside their range at the nominal rate, (K-1)/(K+1) (docs/twin.md)")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.add_argument("--force", action="store_true", help="write the fitted twin even when it predicts the held-out gaits worse than the twin it started from")
    f.set_defaults(func=run_fit)

    r = tsub.add_parser("record", help="walk a Latin-hypercube design of gaits on the rig (journaled and logged) to fit the twin from")
    r.add_argument("--config", type=Path, default=None, help="the rig config (rig.toml); needed unless --dry-run")
    r.add_argument("--port", default=None, help="servo bus port (overrides [rig].port)")
    r.add_argument("--gaits", type=int, default=30, help="gaits in the design (default 30)")
    r.add_argument(
        "--rewalk-top", "--rewalk", dest="rewalk_top", type=int, default=None, metavar="N",
        help="the best N gaits walk once more, for the rig's repeatability (default 10, at most --gaits; 0 = none)",
    )
    r.add_argument("--seed", type=int, default=None, help="the design's seed (default 1)")
    r.add_argument("--periods", type=int, default=None, help="scored periods per trial (default: the config's, 12)")
    r.add_argument("--warmup-periods", "--warmup", dest="warmup_periods", type=int, default=None, help="warm-up periods (default: the config's, 2)")
    r.add_argument("--out", type=Path, default=None, help="session folder (default logs/<time>-...)")
    r.add_argument("--dry-run", action="store_true", help="rehearse on the virtual rig (the twin behind the real driver), not the robot")
    r.add_argument("--twin", type=Path, default=None, metavar="FILE", help="the twin predicting each trial's speed (default: [twin] file, or the default)")
    r.add_argument("--reality", type=Path, default=None, metavar="FILE", help="--dry-run: the virtual rig's own physics (default: the default twin's)")
    r.add_argument("--no-live", action="store_true", help="plain output instead of the live operator view")
    r.add_argument("--bench", action="store_true", help="the servo bench instead of gaits: the robot lifted off the floor, the hub locked; "
                   "per-joint steps and chirps at several amplitudes, speed caps and torque limits (~2 min; docs/twin.md)")
    r.add_argument("--quick", action="store_true", help="--bench: one amplitude, no speed cap (a rehearsal, under a minute)")
    r.add_argument("--morphology", default=None, help="--bench: the robot (default: the config's, else active)")
    r.set_defaults(func=run_record)

    e = tsub.add_parser("export-logs", help="write a session's trial logs in the exchange format (a CSV and a JSON header per trial)")
    e.add_argument("session", type=Path, help="a session folder")
    e.add_argument("--out", type=Path, required=True, help="folder for the exported logs")
    e.set_defaults(func=run_export)


def run_fit(args: argparse.Namespace) -> int:
    from hilgait.trials.app.identify import fit_twin

    check_workers(args.workers)
    given = {k: getattr(args, k) for k in ("evaluations", "periods", "holdout", "seed", "workers", "ensemble") if getattr(args, k) is not None}
    params = None
    if args.params is not None:
        params = tuple(p.strip() for p in args.params.split(",") if p.strip())
        if not params:
            raise UserError("--params: give at least one dotted key, e.g. ax18.latency_s,contact.ground_friction")
    flags = {"servo": args.servo, "params": params, **given, **({"calibrate": True} if args.calibrate else {})}
    return fit_twin(args.logs, args.out, flags, args.base, quiet=args.quiet, force=args.force)


def run_record(args: argparse.Namespace) -> int:
    from hilgait.trials.app.identify import record

    if args.bench:
        from hilgait.trials.app.servo_bench import record_bench

        return record_bench(args.config, args.port, args.out, args.dry_run, args.reality, args.morphology, args.quick)
    if args.quick or args.morphology is not None:
        raise UserError("--quick and --morphology are for the servo bench: give --bench", "a gait design's robot is the config's")

    given = {k: v for k, v in (("periods", args.periods), ("warmup_periods", args.warmup_periods)) if v is not None}
    if args.reality is not None and not args.dry_run:
        raise UserError("--reality is the virtual rig's physics: only with --dry-run")
    rewalk = min(10, args.gaits) if args.rewalk_top is None else args.rewalk_top  # a default never exceeds the gaits given
    return record(args.config, args.gaits, rewalk, args.seed, args.port, args.out, not args.no_live, args.dry_run, given, args.twin, args.reality)


def run_export(args: argparse.Namespace) -> int:
    from hilgait.trials.app.identify import export_logs

    return export_logs(args.session, args.out)
