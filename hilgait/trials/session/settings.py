"""The one schema of a session: everything that decides its results and how its trials run.

``SessionSettings`` is built once per process (from flags, from a rig
config's ``[session]`` table, or from a journal), stored in the journal once,
and passed down; nothing else copies its fields. The rig config's ``[rig]``
and ``[safety]`` tables (``hilgait.trials.session.config``) say where the robot
is and how to keep it safe, not what the session does.

Defaults are the paper's (pop 256 x 50 generations), for the twin. An
on-robot session cannot spend 12,800 trials: where a session is set up for
the rig (a config file, ``--robot dynamixel``, a dry run) the budget the user
did not give is ``ON_ROBOT_BUDGET`` instead, and it ends by re-walking its best
candidates (``ON_ROBOT_REWALK``): those are the only other defaults.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from hilgait.errors import UserError
from hilgait.gait.controller import GaitTiming
from hilgait.gait.genome import genome_length
from hilgait.morphology import MORPHOLOGIES, morphology
from hilgait.optimizer import OPTIMIZERS, Optimizer, Prior, make_optimizer
from hilgait.trial.plan import TrialConfig

ROBOTS = ("twin", "dynamixel")
ON_ROBOT_BUDGET = {"pop": 24, "gens": 20}  # 24 trials of ~17.5 s is ~7 min a generation; 480 trials an evening
ON_ROBOT_REWALK = 3  # a real robot walks a gait differently each time: re-walk the top 3 candidates 3 times


class SettingsError(UserError):
    """A setting out of range; the message starts with the setting's name."""


@dataclass(frozen=True)
class SessionSettings:
    """Everything that decides a session's results (stored in the journal as JSON)."""

    morphology: str = "active"
    robot: str = "twin"  # what walks the trials: "twin" or "dynamixel" (the rig, or a dry run's virtual rig)
    optimizer: str = "ga"
    pop: int = 256  # trials per generation
    gens: int = 50
    mutation: float = 0.5  # GA mutation probability p (Table 2: 0.3, 0.5, 0.7)
    seed: int = 1
    sigma0: float = 0.25  # CMA-ES initial step size, in genome units
    periods: int = 12  # scored gait periods per trial
    warmup_periods: int = 2  # unscored periods before them
    tick_hz: float = 100.0  # control tick
    gait_period: float = 1.0  # s
    duty: float = 0.6  # ground-state fraction of the period
    move_s: float = 1.5  # on the rig: smooth move into each gait's start pose
    reevaluate_elite: bool = True  # on the rig: re-walk the best genome so far once per generation
    reference_every: int = 10  # on the rig: walk the reference gait every N trials (0 = never), to see drift
    max_attempts: int = 3  # attempts per genome; operator actions and host overruns do not count
    budget: int = 0  # bo: trials in all (0 = pop x gens)
    initial: int = 0  # bo: the initial design's size (0 = its default)
    prior: str = "none"  # bo: "twin" = the GP models the rig's residual from the twin's prediction on a candidate set
    prior_candidates: int = 2000  # bo with a twin prior: genomes the twin walks before the session
    rewalk: int = 0  # final phase: walk each of the top ``rewalk_top`` candidates this many times (0 = none; the twin is deterministic)
    rewalk_top: int = 3
    seed_from: str = ""  # warm start: the session folder the seed genomes came from (provenance only)
    # Warm start: genomes the optimizer is given before its first ask (a twin session's best). Stored
    # here, so a resumed session never depends on the folder they came from.
    seed_genomes: tuple[tuple[float, ...], ...] = ()
    # The twin's physics (``TwinPhysics`` as JSON, from --twin FILE or [twin].file): what the twin walks in a
    # twin session, a bo prior and the predictions. Stored here, so a resumed session never needs the file;
    # {} = the default twin. (Validated where it is used: ``sim_twin.physics.physics_from_setting``.)
    twin_physics: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "seed_genomes", tuple(tuple(float(x) for x in g) for g in self.seed_genomes))
        self.check()

    def check(self) -> None:
        """Refuse impossible settings, naming the setting, before any folder exists."""
        _one_of("morphology", self.morphology, MORPHOLOGIES)
        _one_of("robot", self.robot, ROBOTS)
        _one_of("optimizer", self.optimizer, OPTIMIZERS)
        for name in ("pop", "gens", "periods", "max_attempts", "tick_hz", "gait_period", "move_s", "prior_candidates"):
            if not getattr(self, name) > 0:
                raise SettingsError(f"{name}: must be > 0, got {getattr(self, name)}")
        _one_of("prior", self.prior, ("none", "twin"))
        if self.optimizer != "bo":
            given = [name for name, off in (("budget", 0), ("initial", 0), ("prior", "none")) if getattr(self, name) != off]
            if given:
                raise SettingsError(f"{given[0]}: only for the bo optimizer, not {self.optimizer!r}")
        for name in ("warmup_periods", "reference_every", "rewalk", "rewalk_top", "budget", "initial"):
            if getattr(self, name) < 0:
                raise SettingsError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not 0.0 < self.mutation <= 1.0:
            raise SettingsError(f"mutation: a probability in (0, 1], got {self.mutation}")
        if not 0.0 < self.duty < 1.0:
            raise SettingsError(f"duty: a fraction in (0, 1), got {self.duty}")
        if not self.sigma0 > 0:
            raise SettingsError(f"sigma0: must be > 0, got {self.sigma0}")
        n = genome_length(morphology(self.morphology))
        if any(len(g) != n for g in self.seed_genomes) or len(self.seed_genomes) > self.pop:
            raise SettingsError(f"seed_genomes: at most pop = {self.pop} genomes of {n} genes for {self.morphology}")
        if any(not 0.0 <= x <= 1.0 for g in self.seed_genomes for x in g):
            raise SettingsError("seed_genomes: genes must be in [0, 1]")
        if not isinstance(self.twin_physics, dict):
            raise SettingsError(f"twin_physics: a twin physics table (TwinPhysics as JSON), got {self.twin_physics!r}")
        try:
            self.trial_config()
        except UserError as exc:
            raise SettingsError(str(exc)) from None
        self.new_optimizer()  # refuses an impossible budget (e.g. a GA population < 4)

    def trial_config(self) -> TrialConfig:
        return TrialConfig(periods=self.periods, warmup_periods=self.warmup_periods, tick_hz=self.tick_hz, timing=GaitTiming(self.gait_period, self.duty))

    def new_optimizer(self, prior: Prior | None = None) -> Optimizer:
        """A fresh optimizer for these settings, with the seed genomes injected (the state stored as state 0)."""
        dim = genome_length(morphology(self.morphology))
        bo: dict[str, Any] = {"budget": self.budget or None, "initial": self.initial or None, "prior": prior} if self.optimizer == "bo" else {}
        opt = make_optimizer(self.optimizer, dim, self.seed, self.pop, self.gens, mutation=self.mutation, sigma0=self.sigma0, **bo)
        if self.seed_genomes:
            opt.inject(self.seed_genomes)
        return opt

    def describe(self) -> str:
        twin = f", {self.twin_physics.get('servo', '?')} twin from a file" if self.twin_physics else ""
        return f"{self.morphology}, {self.optimizer}, pop {self.pop} x {self.gens}, seed {self.seed}{twin}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "settings") -> SessionSettings:
        """Settings from their JSON form; unknown keys are refused (written by a newer hilgait?)."""
        unknown = sorted(set(d) - {f.name for f in fields(cls)})
        if unknown:
            raise SettingsError(f"{source}: unknown settings {unknown}: written by a newer hilgait?")
        return cls(**d)

    def with_values(self, **values: Any) -> SessionSettings:
        """These settings with some replaced (``None`` values are ignored: a flag not given)."""
        return replace(self, **{k: v for k, v in values.items() if v is not None})


def on_robot_defaults() -> SessionSettings:
    """The defaults of a session set up for the rig: the paper's, with the hardware budget."""
    return SessionSettings(robot="dynamixel", pop=ON_ROBOT_BUDGET["pop"], gens=ON_ROBOT_BUDGET["gens"], rewalk=ON_ROBOT_REWALK)


def setting_names() -> tuple[str, ...]:
    return tuple(f.name for f in fields(SessionSettings))


def _one_of(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise SettingsError(f"{name}: {value!r} is not one of {', '.join(choices)}")
