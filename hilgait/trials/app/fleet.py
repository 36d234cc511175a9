"""Several rigs, one session: the fleet's rigs as data, opened as Ray actors, and the session run over them.

A fleet is a list of ``RigSpec`` (a name, the rig's config, which rig to
open): robots from their own config files (``evolve --rigs rigA.toml,rigB.toml``,
named by the files' stems), virtual rigs on simulated time (``dry-run --rigs N``:
``v1..vN``, or ``--realities a.toml,b.toml``: named by the files' stems, each
rig on its own reality), or the rigs served on a Ray cluster (``hilgait rig
serve``; ``evolve --ray ADDRESS``). ``open_fleet`` starts a local Ray (localhost,
no dashboard) with one custom resource per rig (``rig:<name>``) and one actor per
spec, or joins the cluster at ``--ray ADDRESS``; on the way out every rig it
opened is closed (torque off) and a served rig is made limp (it stays served).

The journal stores the fleet (``FLEET`` meta: each rig's name, config and
calibration, or its virtual rig's faults and reality), so ``evolve --resume DIR
[--rigs NAMES]`` reopens all of them or the named subset: a rig that is gone
walks nothing, its slots go to the others.
"""

from __future__ import annotations

import contextlib
import queue
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hilgait.errors import UserError
from hilgait.optimizer import Optimizer
from hilgait.sim_twin.faults import Faults, parse_faults
from hilgait.sim_twin.reality import Reality, reality_from_setting, reality_setting
from hilgait.trials.app.export import export_session
from hilgait.trials.app.hardware import DRY_RUN_FAULTS
from hilgait.trials.app.live import live_view
from hilgait.trials.app.onrobot import DRY_RUN_DEFAULTS, RigChoice, calibration_text, start_session
from hilgait.trials.app.physics_files import read_reality
from hilgait.trials.app.rigworker import ACTOR_PREFIX, NAMESPACE, ray_actor
from hilgait.trials.app.summary import summary_lines
from hilgait.trials.evaluation.fleet import FleetEvaluator
from hilgait.trials.evaluation.robot import SessionStopped
from hilgait.trials.evaluation.twin import check_ray_address, init_ray
from hilgait.trials.evaluation.view import SessionView
from hilgait.trials.session.config import Config, merged_config, parse_config
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import TrialError, open_optimizer, run_session

FLEET = "fleet"  # journal meta: the fleet's rigs (RigSpec.to_meta each)
CLOCKS = "fleet_clocks"  # journal meta: each rig's clock (s) when the session's last run ended (simulated rig time for virtual rigs)
CLOSE_S = 30.0  # seconds a rig has to turn its torque off and close when the session ends


@dataclass(frozen=True)
class RigSpec:
    """One rig of a fleet as data: its name, its config (its [rig], [safety]; the session's settings) and what to open."""

    name: str
    config: Config
    choice: RigChoice

    def to_meta(self) -> dict[str, Any]:
        c = self.choice
        return {
            "name": self.name, "config": self.config.rig_dict(), "calibration": c.calibration_text or "",
            "faults": None if c.faults is None else c.faults.to_dict(), "reality": None if c.reality is None else reality_setting(c.reality),
        }

    @classmethod
    def from_meta(cls, d: dict[str, Any], journal: Journal) -> RigSpec:
        cfg = parse_config(d["config"], f"{journal.folder} (rig {d['name']}'s stored config)", base=journal.settings)
        reality = None if d.get("reality") is None else reality_from_setting(d["reality"], f"{journal.folder}: rig {d['name']}'s reality")
        faults = None if d.get("faults") is None else Faults.from_dict(d["faults"])
        return cls(d["name"], cfg, RigChoice(None, faults, reality, False, d.get("calibration") or None))


def hardware_rigs(paths: Sequence[Path], given: dict[str, Any]) -> list[RigSpec]:
    """Robots from their config files (flags over each file), named by the files' stems; a file twice, two rigs on one
    port or two morphologies refused."""
    seen: dict[str, Path] = {}
    specs = []
    for path in paths:
        name = path.stem
        if name in seen:
            why = "is given twice" if seen[name].resolve() == path.resolve() else f"and {seen[name]} name the same rig"
            raise UserError(f"--rigs: {path} {why}", "give each rig's config once; rigs are named by their files' names")
        seen[name] = path
        cfg = merged_config(path, None, {**given, "robot": "dynamixel"}, None)
        if not cfg.rig.port:
            raise UserError(f"--rigs: {path} has no [rig].port", "set the servo bus's port in each rig's config")
        specs.append(RigSpec(name, cfg, RigChoice(None, calibration_text=calibration_text(cfg))))
    check_fleet(specs)
    ports = [s.config.rig.port for s in specs]
    twice = sorted({p for p in ports if ports.count(p) > 1})
    if twice:
        raise UserError(f"--rigs: two rigs on one servo bus ({twice[0]})", "one rig per USB adapter: give each rig its own [rig].port (docs/operator.md)")
    return specs


def virtual_rigs(cfg: Config, faults: Faults, rigs: Sequence[RigSpec]) -> list[RigSpec]:
    """Virtual rigs on simulated time, one per given rig (its name, reality and its own faults, else the session's
    ``faults``: ``dry-run --rig-faults``), all on the session config."""
    return [RigSpec(r.name, cfg, RigChoice(None, r.choice.faults or faults, r.choice.reality, False)) for r in rigs]


def check_fleet(specs: Sequence[RigSpec]) -> None:
    if not specs:
        raise UserError("--rigs: no rig given", "give two or more rig configs, comma-separated")
    morphs = {s.name: s.config.session.morphology for s in specs}
    if len(set(morphs.values())) > 1:
        listed = ", ".join(f"{n}: {m}" for n, m in morphs.items())
        raise UserError(f"--rigs: the rigs are different robots ({listed})", "one session evolves one morphology: run each robot in its own session")


def stored_fleet(journal: Journal, names: Sequence[str] | None) -> list[RigSpec]:
    """The journal's fleet, or the subset ``names`` of it (a config path means its stem); an unknown name refused."""
    stored = [RigSpec.from_meta(d, journal) for d in journal.meta(FLEET) or []]
    if names is None:
        return stored
    known = {s.name: s for s in stored}
    wanted = [Path(n).stem if n.endswith(".toml") else n for n in names]
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise UserError(f"--rigs: {unknown[0]} was not a rig of the session in {journal.folder}", f"its rigs: {', '.join(sorted(known))}")
    return [known[n] for n in dict.fromkeys(wanted)]


@contextlib.contextmanager
def open_fleet(specs: Sequence[RigSpec], address: str | None) -> Iterator[list[tuple[str, Any]]]:
    """The fleet's rig actors: one per spec (on a local Ray with one ``rig:<name>`` resource each, or on the cluster at
    ``address``), or, with no specs and an ``address``, every rig served there. Closed (torque off) on the way out."""
    if address is not None:
        check_ray_address(address)
    import ray

    started = not ray.is_initialized()
    if started:
        init_ray(max(len(specs), 1), address, NAMESPACE, None if address is not None else {ACTOR_PREFIX + s.name: 1.0 for s in specs})
    owned: list[Any] = []
    served: list[Any] = []
    try:
        rigs: list[tuple[str, Any]] = []
        for s in specs:
            options: dict[str, Any] = {"resources": {ACTOR_PREFIX + s.name: 1.0}} if address is None else {}
            actor = ray_actor(**options).remote(s.name, s.config, s.choice)
            owned.append(actor)
            rigs.append((s.name, actor))
        for name, actor in rigs:  # every rig open before the session's folder is written
            try:
                ray.get(actor.info.remote())
            except ray.exceptions.RayError as exc:
                raise UserError(f"rig {name} did not open: {_cause(exc)}", "fix its config (its port: hilgait scan; hilgait doctor) and start again") from None
        if not specs:
            names = sorted(n for n in ray.util.list_named_actors() if n.startswith(ACTOR_PREFIX))
            if not names:
                raise UserError(
                    f"--ray {address}: no rig is served on that cluster", "on each rig's computer: hilgait rig serve --config RIG.toml --ray ADDRESS",
                )
            for n in names:
                actor = ray.get_actor(n, namespace=NAMESPACE)
                served.append(actor)
                rigs.append((n[len(ACTOR_PREFIX):], actor))
        yield rigs
    finally:
        closing = [a.close.remote() for a in owned] + [a.release.remote() for a in served]
        with contextlib.suppress(Exception):
            ray.wait(closing, num_returns=len(closing), timeout=CLOSE_S)
        for s, a in zip(specs, owned):
            _say_torque(s.name, a, ray)
        for a in owned:
            with contextlib.suppress(Exception):
                ray.kill(a)
        if started:
            ray.shutdown()


def served_spec(config: Path | None, name: str | None, port: str | None, dry_run: bool, morphology: str | None, reality: Path | None) -> RigSpec:
    """The rig ``rig serve`` opens: the robot of ``config`` (its port, calibration, joint map, [safety]), or a virtual rig on
    simulated time (``dry_run``, on ``reality``); named ``name``, else the config file's stem."""
    if not dry_run and config is None:
        raise UserError("rig serve needs the rig's config", "give --config RIG.toml (or --dry-run for a virtual rig)")
    if reality is not None and not dry_run:
        raise UserError("--reality is a virtual rig's physics", "add --dry-run, or drop --reality")
    given = {"robot": "dynamixel", **({"morphology": morphology} if morphology else {})}
    rig_name = name or (config.stem if config is not None else "virtual")
    if dry_run:
        cfg = merged_config(config, DRY_RUN_DEFAULTS, given, "virtual")
        return RigSpec(rig_name, cfg, RigChoice(None, DRY_RUN_FAULTS, read_reality(reality) if reality is not None else None))
    cfg = merged_config(config, None, given, port)
    if not cfg.rig.port:
        raise UserError(f"{config}: no [rig].port", "set the servo bus's port, or give --port")
    return RigSpec(rig_name, cfg, RigChoice(None, calibration_text=calibration_text(cfg)))


def serve(spec: RigSpec, address: str | None) -> int:
    """``hilgait rig serve``: open the rig behind a Ray actor named ``rig:<name>`` on this computer's node of the cluster at
    ``address`` (None: the cluster ``ray start`` started here), until Ctrl-C or SIGTERM; torque off and closed on the way out.

    The actor is pinned to this node (it holds this computer's USB adapter), and takes the node's ``rig:<name>`` resource
    when ``ray start --resources`` gave it one. This process owns it: a head that comes and goes does not close it.
    """
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    if address is not None:
        check_ray_address(address)
    init_ray(None, address or "auto", NAMESPACE)
    name = ACTOR_PREFIX + spec.name
    node = ray.get_runtime_context().get_node_id()
    options: dict[str, Any] = {"name": name, "namespace": NAMESPACE, "scheduling_strategy": NodeAffinitySchedulingStrategy(node, soft=False)}
    here: dict[str, Any] = next((n for n in ray.nodes() if n.get("NodeID") == node), {})
    if name in here.get("Resources", {}):
        options["resources"] = {name: 1.0}
    if served_actor(spec.name) is not None:
        raise UserError(f"rig {spec.name} is already served on this cluster", "stop the other  hilgait rig serve, or give this rig another --name")
    actor = ray_actor(**options).remote(spec.name, spec.config, spec.choice, echo=True)
    try:
        try:
            info = ray.get(actor.info.remote())
        except ray.exceptions.RayError as exc:
            raise UserError(f"rig {spec.name} did not open: {_cause(exc)}", "fix its config and port (hilgait doctor)") from None
        print(f"rig {info.name} served ({info.morphology}{', simulated time' if info.simulated else ''}) as {name}; Ctrl-C to stop, torque off", flush=True)
        while True:
            time.sleep(1.0)
            try:
                for line in ray.get(actor.news.remote(), timeout=30):  # the rig's own lines: trials, rests, faults, its watchdog
                    print(line, flush=True)
            except ray.exceptions.RayError as exc:
                raise UserError(f"rig {spec.name}'s actor is gone ({str(exc).strip().splitlines()[0]})", "start  hilgait rig serve  again") from None
    except KeyboardInterrupt:
        print(f"rig {spec.name}: stopping, torque off", flush=True)
        return 0
    finally:
        with contextlib.suppress(Exception):
            ray.get(actor.close.remote(), timeout=CLOSE_S)
            for line in ray.get(actor.news.remote(), timeout=CLOSE_S):
                print(line, flush=True)
        with contextlib.suppress(Exception):
            ray.kill(actor)
        ray.shutdown()


def _say_torque(name: str, actor: Any, ray: Any) -> None:
    """Each closed rig's torque as the rig reads it (a virtual rig: its servos' registers): off, or on, loudly."""
    try:
        on = [i for i, t in enumerate(ray.get(actor.torque.remote(), timeout=10)) if t]
    except Exception as exc:  # the rig's process gone: its own watchdog and the servos' power are all there is
        print(f"rig {name}: torque not read at exit ({_cause(exc)}); check that its servos are limp")
        return
    print(f"rig {name}: torque off" if not on else f"rig {name}: TORQUE STILL ON at exit (servos {on}): switch its power off")


def _cause(exc: BaseException) -> str:
    """The last line of a Ray error's text: the exception the actor raised (a missing port's ``UserError``)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    last = lines[-1] if lines else type(exc).__name__
    return last.split(": ", 1)[1] if last.startswith(("hilgait.", "UserError", "ConfigError")) and ": " in last else last


def served_actor(name: str) -> Any | None:
    """The actor of rig ``name`` served on the cluster this process joined, or None."""
    import ray

    try:
        return ray.get_actor(ACTOR_PREFIX + name, namespace=NAMESPACE)
    except ValueError:
        return None


def run_fleet(
    folder: Path, cfg: Config, specs: Sequence[RigSpec], address: str | None, journal: Journal | None = None, meta: dict[str, Any] | None = None,
    live: bool = False,
) -> list[str]:
    """Open the fleet, then write the new session folder (with the fleet in its meta) or take the resumed ``journal``, run
    the session to its end over the fleet's rigs (``live``: the live view, a row per rig, its keys), export; the summary
    comes back, with each rig's clock."""
    started = time.monotonic()
    try:
        try:
            with open_fleet(specs, address) as rigs:
                if journal is None:
                    journal = start_session(folder, cfg, "", **{**(meta or {}), FLEET: [s.to_meta() for s in specs]})
                evaluator = FleetEvaluator(rigs, journal, reconnect=served_actor if not specs else None)
                n = len(evaluator.rigs)
                if journal.settings.pop % n:
                    print(f"note: a batch of {journal.settings.pop} on {n} rigs leaves rigs idle in its last round (a multiple of {n} would not)")
                opt = _run(journal, evaluator, live)
                clocks = evaluator.clocks()
                journal.put_meta(CLOCKS, clocks)
                export_session(journal)
                wall = time.monotonic() - started
                kind = "simulated rig time" if evaluator.simulated else "rig clocks"
                each = ", ".join(f"{k} {v:.0f} s" for k, v in clocks.items())
                more = [
                    f"{kind}: {each}; makespan {max(clocks.values()):.0f} s in {wall:.0f} s of wall time",
                    f"report: hilgait report {folder}",
                ]
                return summary_lines(journal, opt, more)
        finally:
            if journal is not None:
                journal.close()
    except (SessionStopped, TrialError) as exc:
        raise UserError(str(exc), f"session kept in {folder}: continue with  hilgait evolve --resume {folder}") from None


def _run(journal: Journal, evaluator: FleetEvaluator, live: bool) -> Optimizer:
    s = journal.settings
    opt = open_optimizer(journal)
    gens = opt.generations
    view = SessionView(
        title=f"hilgait: {s.morphology}, {s.optimizer}, pop {s.pop} x {gens}, {len(evaluator.rigs)} rigs", generations=gens, status="walking",
    )

    def seen(g: int) -> None:  # the head's numbers: the generation, the best so far, the walks left
        view.generation = min(g, gens - 1)
        view.remaining_trials = max(0, s.pop * gens - journal.count_trials()[0])
        best = journal.best()
        if best is not None:
            view.best_fitness, view.best_speed = best["fitness"], best["speed"]

    def on_generation(g: int, stats: dict[str, float]) -> None:
        seen(g + 1)
        evaluator.on_generation(g, s.optimizer)

    seen(len(journal.generations()))
    with live_view(view, queue.Queue(), enabled=live, rigs=evaluator.rig_states, send=evaluator.command):
        try:
            return run_session(journal, evaluator, on_generation=on_generation)
        finally:
            evaluator.close()


def default_realities(n: int, reality: Reality | None) -> list[tuple[str, Reality | None]]:
    """``dry-run --rigs N``: rigs v1..vN, all on ``reality`` (None: the twin's physics)."""
    if n < 1:
        raise UserError(f"--rigs {n}: need one or more virtual rigs")
    return [(f"v{k + 1}", reality) for k in range(n)]


def dry_run_rigs(n: int | None, realities: str | None, reality: Path | None, rig_faults: Sequence[str], faults: str) -> tuple[RigSpec, ...]:
    """The virtual rigs of ``dry-run --rigs N`` (named v1..vN, each ``reality`` or the twin) or ``--realities A.toml,B.toml``
    (named by the files' stems), each with the session's ``faults`` and its own ``--rig-faults RIG:SPEC`` over them."""
    if realities is not None:
        paths = [Path(name.strip()) for name in realities.split(",") if name.strip()]
        stems = [p.stem for p in paths]
        twice = sorted({name for name in stems if stems.count(name) > 1})
        if twice:
            raise UserError(f"--realities: two files name the rig {twice[0]}", "give each rig's reality once, in files of different names")
        named: list[tuple[str, Reality | None]] = [(p.stem, read_reality(p, f"--realities {p}")) for p in paths]
    else:
        named = default_realities(n if n is not None else 1, read_reality(reality) if reality is not None else None)
    own = rig_faults_by_name(rig_faults, faults, [name for name, _ in named])
    return tuple(RigSpec(name, Config(), RigChoice(None, own.get(name), physics)) for name, physics in named)


def rig_faults_by_name(items: Sequence[str], faults: str, names: Sequence[str]) -> dict[str, Faults]:
    """``--rig-faults RIG:SPEC`` (may repeat): each named rig's faults, its SPEC's keys over the session's ``--faults``."""
    base, own = parse_faults(faults, DRY_RUN_FAULTS), {}
    for item in items:
        name, sep, spec = item.partition(":")
        if not sep or name not in names:
            raise UserError(f"--rig-faults {item}: no rig named {name!r}", f"give RIG:SPEC with RIG one of {', '.join(names)}")
        if name in own:
            raise UserError(f"--rig-faults: rig {name}'s faults are given twice", "give each rig's faults once, comma-separated in one SPEC")
        own[name] = parse_faults(spec, base)
    return own
