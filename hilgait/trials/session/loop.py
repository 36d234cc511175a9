"""The evolution loop: an optimizer, an ``Evaluator`` and a ``Journal``, resumable trial by trial.

``run_session`` asks the optimizer for a generation, evaluates the slots not
yet journaled (each trial is committed as it finishes), re-runs invalid
trials up to ``max_attempts`` times, tells the optimizer and stores its state
with the generation's statistics. Each generation's batch is journaled when
it is asked, before any of its trials walks. Resume (``--resume DIR``) is the
same call on an existing journal: restore the last state, ask() again, and
hand the optimizer the journaled batch (``adopt``): the journal wins, so a
journal copied to another computer, whose CPU computes the ask in other last
bits (or flips an eigenvector's sign), resumes without walking anything twice
or losing anything; the drift is logged, never refused. An optimizer that
learns from walks it did not ask for (bo, ``Observer``) is told, just before
each tell, the valid elite and reference checks journaled since its last
state (``observe_checks``), so a resumed session tells it the same walks; in a session over
several rigs bo is told which rig walked each trial and check (``BayesOpt.label``), and
learns a per-rig offset. Journals written
before batches existed (schema 1, 2) can only be checked against a re-ask:
their journaled trials must match it within ``OLD_JOURNAL_TOLERANCE``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.morphology import morphology
from hilgait.optimizer import BayesOpt, Optimizer, Prior, restore
from hilgait.optimizer.base import Observer
from hilgait.trial.outcome import Evaluator, Invalid, Outcome
from hilgait.trial.result import standing_result
from hilgait.trials.session.journal import Journal, JournalError
from hilgait.trials.session.rewalk import rewalk_phase, rewalks_done

_OPERATOR = (Invalid.PAUSED, Invalid.SKIPPED, Invalid.ABORTED)
MAX_UNCOUNTED = 10  # re-runs per slot for reasons that are not the genome's (host overruns) before the session gives up
# A journal without batches: its trials' genomes may differ from this machine's re-ask by a float's noise (~1e-16 per
# gene, another CPU's kernels), never by 1e-9 unless the optimizer itself differs (another version, a flipped eigenvector).
OLD_JOURNAL_TOLERANCE = 1e-9
log = logging.getLogger(__name__)


class TrialError(UserError):
    """A slot stayed invalid after every allowed attempt."""


TrialCallback = Callable[[int, int, Outcome], None]  # (generation, slot, outcome)
GenerationCallback = Callable[[int, dict[str, float]], None]  # (generation, statistics)


OBSERVED = ("elite", "reference")  # the checks an Observer learns from (the final re-walks come after its last tell)
PRIOR = "prior"  # journal meta: the bo prior's candidate set, stored once (the states keep only its digest)


def session_prior(journal: Journal) -> Prior | None:
    stored = journal.meta(PRIOR)
    return None if stored is None else Prior.from_json(stored)


def optimizer_state(opt: Optimizer, prior: Prior | None) -> dict[str, Any]:
    """The state to journal: a bo optimizer's prior arrays are in the journal once, not in every state."""
    return opt.state(prior_arrays=False) if prior is not None and isinstance(opt, BayesOpt) else opt.state()


def last_optimizer(journal: Journal) -> Optimizer | None:
    """The optimizer at the journal's last stored state (None before state 0); writes nothing."""
    last = journal.last_state()
    if last is None:
        return None
    generation, state = last
    opt = restore(state, session_prior(journal))
    if opt.generation != generation:
        raise JournalError(f"journal state {generation} holds an optimizer at generation {opt.generation}")
    return opt


def open_optimizer(journal: Journal) -> Optimizer:
    """The optimizer at the journal's last stored state (or a fresh one, stored as state 0)."""
    opt = last_optimizer(journal)
    if opt is None:
        prior = session_prior(journal)
        opt = journal.settings.new_optimizer(prior)  # with the warm start's genomes injected: part of state 0
        journal.save_state(0, optimizer_state(opt, prior))
    return opt


def finished_optimizer(journal: Journal) -> Optimizer | None:
    """The optimizer of a session with nothing left to walk (its last state stops, its final re-walks are in), else None:
    resuming such a session needs no rig."""
    opt = last_optimizer(journal)
    return opt if opt is not None and opt.stop() and rewalks_done(journal) else None


def run_session(
    journal: Journal,
    evaluator: Evaluator,
    on_trial: TrialCallback | None = None,
    on_generation: GenerationCallback | None = None,
) -> Optimizer:
    """Evolve until the optimizer stops, journaling every trial; safe to call again after a crash.

    A slot is re-run until it is valid, at most ``max_attempts`` times for
    reasons that count against the genome (``Invalid.counts_as_attempt``);
    operator actions never count, host overruns up to ``MAX_UNCOUNTED`` times.
    A genome that used up its attempts is recorded as failed, scored as a
    standing robot (``standing_result``), and the session goes on; only a host
    that cannot keep the tick stops it (``TrialError``). When the optimizer
    stops, the final re-walk phase runs (``rewalk``; none by default on the twin).
    """
    s = journal.settings
    max_attempts = s.max_attempts
    prior = session_prior(journal)
    opt = open_optimizer(journal)
    while not opt.stop():
        g = opt.generation
        done = journal.valid_trials(g)
        genomes = generation_batch(journal, opt, done)
        results = {slot: r for slot, (_, r) in done.items()}
        counted = dict.fromkeys(range(len(genomes)), 0)
        uncounted = dict.fromkeys(range(len(genomes)), 0)
        for slot, kinds in journal.invalid_kinds(g).items():  # attempts before an interruption still count
            counted[slot] = sum(k.counts_as_attempt for k in kinds)
            uncounted[slot] = sum(not k.counts_as_attempt and k not in _OPERATOR for k in kinds)
        while True:
            missing = [s for s in range(len(genomes)) if s not in results and counted[s] < max_attempts and uncounted[s] < MAX_UNCOUNTED]
            if not missing:
                break
            for slot, outcome in zip(missing, evaluator.evaluate([genomes[s] for s in missing])):
                journal.add_trial(g, slot, genomes[slot], outcome)
                if outcome.valid and outcome.result is not None:
                    results[slot] = outcome.result
                elif _counts(outcome):
                    counted[slot] += 1
                elif outcome.invalid not in _OPERATOR:
                    uncounted[slot] += 1
                if on_trial is not None:
                    on_trial(g, slot, outcome)
        failed_slots = journal.failed_slots(g)
        for slot in [k for k in range(len(genomes)) if k not in results and counted[k] >= max_attempts]:
            failed_slots.add(slot)
            results[slot] = standing_result(s.trial_config(), morphology(s.morphology), genomes[slot])
            journal.add_trial(g, slot, genomes[slot], Outcome(results[slot], extra={"failed_attempts": counted[slot]}), failed=True)
        missing = [k for k in range(len(genomes)) if k not in results]
        if missing:
            raise TrialError(
                f"generation {g + 1}: slots {[k + 1 for k in missing]} stayed invalid {MAX_UNCOUNTED} times for reasons that are not the gait's"
                " (the bus, the hub tracking, the battery or a host that could not keep the tick)",
                "fix the cause (hilgait report lists the reasons) and --resume",
            )
        fitness = np.array([results[k].fitness for k in range(len(genomes))], dtype=float)
        told = fitness.copy()
        if opt.accepts_infeasible:  # bo: a failed genome is an infeasible point, not a fitness value
            told[[k for k in failed_slots if k < len(told)]] = np.nan
        observe_checks(journal, opt)
        rigs = journal.slot_rigs(g)
        if rigs and isinstance(opt, BayesOpt):  # several rigs: bo learns a per-rig offset
            opt.label([rigs.get(k) for k in range(len(genomes))])
        opt.tell(genomes, told)
        stats = journal.finish_generation(g, fitness, optimizer_state(opt, prior))
        if on_generation is not None:
            on_generation(g, {**stats, **prior_stats(opt)})
    rewalk_phase(journal, evaluator, opt)  # the top candidates walked again (rig sessions; twin sessions do not, by default)
    return opt


def observe_checks(journal: Journal, opt: Optimizer) -> None:
    """Tell an ``Observer`` the valid elite and reference checks it has not seen: the journal's, in order, from its
    ``observed`` count on (the count is in its state, so a resumed session observes the same walks). The reference
    gait's walks are evidence on that gait, not on the noise (``noise=False``: its drift is not modelled). A state
    from before observe (``observed`` None) observes nothing."""
    if not isinstance(opt, Observer) or opt.observed is None:
        return
    walks = [c for c in journal.checks() if c["valid"] and c["kind"] in OBSERVED]
    for c in walks[opt.observed :]:
        genome, fitness = np.array([c["genome"]], dtype=float), np.array([c["fitness"]], dtype=float)
        if c.get("rig") and isinstance(opt, BayesOpt):  # a fleet's walk: its rig's offset
            opt.observe(genome, fitness, noise=c["kind"] != "reference", rigs=[c["rig"]])
        else:
            opt.observe(genome, fitness, noise=c["kind"] != "reference")


def prior_stats(opt: Optimizer | None) -> dict[str, float]:
    """A bo prior's weight (1 when not learned), its Spearman rho with the walked fitness, the trials it rests on and
    whether the weight is learned (1.0) or fixed (0.0); empty without a bo prior or a feasible trial."""
    if not isinstance(opt, BayesOpt) or opt.prior_weight is None:
        return {}
    return {"prior_weight": opt.prior_weight, "prior_spearman": opt.prior_rank_correlation(), "prior_trials": float(len(opt.y)),
            "prior_learned": float(opt.learn_weight)}


def generation_batch(journal: Journal, opt: Optimizer, done: dict[int, tuple[np.ndarray, Any]]) -> np.ndarray:
    """This generation's genomes: the journaled batch where there is one (adopted by the optimizer), else the
    optimizer's ask, journaled now, before any of them walks.

    A journal from before batches holds trials of this generation but no batch: the re-ask must match them within
    ``OLD_JOURNAL_TOLERANCE`` (else a ``JournalError`` naming both genomes), and the walked genomes are adopted.
    """
    g = opt.generation
    asked = opt.ask()
    stored = batch = journal.batch(g)
    if batch is None and done:  # a schema 1 or 2 journal, cut in this generation
        batch = asked.copy()
        for slot, (genome, _) in sorted(done.items()):
            worst = np.inf if slot >= len(asked) or genome.shape != asked[slot].shape else float(np.abs(genome - asked[slot]).max())
            if not worst <= OLD_JOURNAL_TOLERANCE:
                raise JournalError(
                    f"journaled trial (generation {g + 1}, slot {slot + 1}) is not the genome the restored optimizer asks for"
                    f" (journal {np.round(genome, 6).tolist()}, re-ask {np.round(asked[slot], 6).tolist() if slot < len(asked) else 'none'};"
                    f" differs by {worst:.3g} > {OLD_JOURNAL_TOLERANCE:g} per gene)",
                    "this journal predates journaled batches: resume it on the machine and hilgait version that wrote it",
                )
            batch[slot] = genome
    if batch is None:
        journal.save_batch(g, asked)
        return asked
    try:
        drift = opt.adopt(batch)
    except ValueError as exc:
        raise JournalError(f"{journal.folder}: generation {g + 1}'s journaled batch does not fit the session's optimizer: {exc}") from None
    if drift > 0.0:
        log.warning(
            "generation %d: the journaled batch differs from this machine's re-ask by up to %.3g per gene; the journal's is walked and told", g + 1, drift,
        )
    if stored is None:  # an old journal's batch, made of its walked trials: journaled from now on
        journal.save_batch(g, batch)
    return opt.ask()


def _counts(outcome: Outcome) -> bool:
    return outcome.invalid is None or outcome.invalid.counts_as_attempt


