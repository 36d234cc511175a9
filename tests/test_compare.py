"""``hilgait compare``: the tables against the journals, the statistics against hand-computed cases, the refusals."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np
import pytest

from hilgait.cli import main
from hilgait.errors import UserError
from hilgait.gait.genome import genes, genome_length
from hilgait.morphology import morphology
from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trial.result import TrialResult
from hilgait.trials.app.compare import compare, run_compare
from hilgait.trials.app.compare.stats import (
    bootstrap_ci,
    bootstrap_difference_ci,
    pooled_std,
    rank_test,
    rewalks_for_difference,
    smallest_p,
    walks_needed,
)
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.settings import SessionSettings

MORPHS = ("nofoot", "static", "active")


@pytest.fixture(scope="module")
def twin_study(tmp_path_factory) -> Path:
    """Three short twin sessions, one per morphology, made with the CLI, in one folder (as a study lays them out)."""
    root = tmp_path_factory.mktemp("twin")
    for m in MORPHS:
        argv = [
            "evolve",
            "--robot",
            "twin",
            "--morphology",
            m,
            "--optimizer",
            "random",
            "--pop",
            "4",
            "--gens",
            "2",
            "--periods",
            "1",
            "--warmup",
            "0",
            "--workers",
            "1",
            "--out",
            str(root / m),
        ]
        assert main(argv) == 0
    return root


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def walk(speed: float, periods: int = 4) -> TrialResult:
    distance = speed * periods  # gait period 1 s
    return TrialResult(fitness=100.0 * distance, distance=distance, speed=speed, joint_travel=1.0, clamped=0, period_distance=(distance / periods,) * periods)


def rig_session(
    folder: Path,
    morph: str,
    speeds: list[float],
    rewalks: dict[int, list[float]] | None = None,
    elite: list[float] | None = None,
    gens: int = 1,
    finished: bool = True,
    periods: int = 4,
    predicted: bool = False,
    duration_s: float = 20.0,
) -> list[np.ndarray]:
    """A journal as an on-robot session writes it: one generation of trials, then checks (re-walks or elite walks); its genomes."""
    s = SessionSettings(morphology=morph, robot="dynamixel", optimizer="random", pop=len(speeds), gens=gens, periods=periods, warmup_periods=1)
    genomes = list(np.random.default_rng(len(folder.name)).random((len(speeds), genome_length(morphology(morph)))))
    with Journal.create(folder, s, {"config": {"rig": {}, "safety": {}}}) as j:
        for slot, v in enumerate(speeds):
            extra = {"duration_s": duration_s, **({"predicted_speed": v + 0.1} if predicted else {})}
            j.add_trial(0, slot, genomes[slot], Outcome(walk(v, periods), extra=extra))
        if finished:
            j.finish_generation(0, np.array([walk(v, periods).fitness for v in speeds]), {"kind": "random"})
        best = int(np.argmax(speeds))
        for v in elite or []:
            j.add_check(0, "elite", genomes[best], Outcome(walk(v, periods), extra={"duration_s": duration_s}))
        for i, vs in (rewalks or {}).items():
            for v in vs:
                j.add_check(0, "rewalk", genomes[i], Outcome(walk(v, periods), extra={"duration_s": duration_s}))
    return genomes


# -- the tables against the journals ------------------------------------------------------------


def test_twin_tables_match_the_journals(twin_study: Path, tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", str(twin_study), "--out", str(out)]) == 0  # a folder of sessions is expanded
    for name in ("compare.md", "table4.csv", "table3.csv", "sessions.csv", "walks.csv", "stats.csv", "best_so_far.png", "rewalk_spread.png"):
        assert (out / name).is_file(), name
    assert (out / "best_so_far.png").read_bytes()[:4] == b"\x89PNG"
    t4 = {r["group"]: r for r in read_csv(out / "table4.csv")}
    t3 = {(r["group"], r["quantity"]): r for r in read_csv(out / "table3.csv")}
    assert list(t4) == ["active", "static", "nofoot"]  # the paper's order
    for m in MORPHS:
        with Journal.open(twin_study / m) as j:
            best, (valid, invalid) = j.best(), j.count_trials()
            last = j.generations()[-1]["generation"]
            pop = j.valid_trials(last)
        row = t4[m]
        assert row["source"] == "best trial"  # random search never walks a genome twice; the twin needs no re-walks
        assert float(row["speed_mean_m_s"]) == pytest.approx(best["speed"])
        assert float(row["distance_mean_m"]) == pytest.approx(best["distance"])
        assert float(row["time_mean_s"]) == pytest.approx(1.0)  # 1 scored period of 1 s
        assert (int(row["trials_valid"]), int(row["trials_invalid"])) == (valid, invalid) == (8, 0)
        assert float(row["simulated_time_s"]) == pytest.approx(8 * (0 + 1) * 1.0)  # (warm-up + periods) x gait period per trial
        fit = np.array([pop[k][1].fitness for k in sorted(pop)])
        assert float(t3[(m, "fitness")]["population_mean"]) == pytest.approx(fit.mean())
        assert float(t3[(m, "fitness")]["population_std"]) == pytest.approx(fit.std())  # ddof 0, as hilgait study
        assert float(t3[(m, "fitness")]["best_mean"]) == pytest.approx(best["fitness"])
        g = np.vstack([pop[k][0] for k in sorted(pop)])
        for i, gene in enumerate(genes(morphology(m))):
            assert float(t3[(m, gene.name)]["population_mean"]) == pytest.approx(g[:, i].mean())
            assert float(t3[(m, gene.name)]["population_std"]) == pytest.approx(g[:, i].std())
            assert float(t3[(m, gene.name)]["best_mean"]) == pytest.approx(best["genome"][i])
        assert (m, "ankle_extension_amount") in t3 if m == "active" else (m, "ankle_extension_amount") not in t3
    md = (out / "compare.md").read_text()
    assert "sessions, each by" in md  # twin sessions are deterministic: the unit is the session
    assert "not enough sessions (1 vs 1" in md and "needs 4 per group" in md
    assert "Trial noise: not measured (the twin is deterministic)" in md


def test_rig_sessions_rewalks_statistics_and_predictions(tmp_path: Path) -> None:
    static = [0.22, 0.25, 0.23, 0.26]
    active = [0.07, 0.09, 0.08, 0.10, 0.06]
    # static: two re-walked candidates, genome 1 wins by mean fitness; active: one candidate; predictions on the static trials
    rig_session(tmp_path / "static", "static", [0.20, 0.30, 0.10, 0.28], rewalks={1: static, 3: [0.21, 0.20]}, predicted=True)
    rig_session(tmp_path / "active", "active", [0.12, 0.05, 0.11], rewalks={0: active})
    c = compare([tmp_path / "static", tmp_path / "active"])
    assert c.unit == "walks" and [g.name for g in c.groups] == ["active", "static"]
    s = c.groups[1].sessions[0]
    assert s.best.source == "re-walk phase" and list(s.best.speed) == static
    assert s.trial_time_s == pytest.approx(20.0 * (4 + 6))  # the trials' own duration_s, trials and checks
    out = tmp_path / "out"
    assert run_compare([tmp_path / "static", tmp_path / "active"], out) == 0
    t4 = {r["group"]: r for r in read_csv(out / "table4.csv")}
    assert float(t4["static"]["speed_mean_m_s"]) == pytest.approx(np.mean(static))
    assert float(t4["static"]["speed_std_m_s"]) == pytest.approx(np.std(static, ddof=1))
    assert float(t4["active"]["distance_mean_m"]) == pytest.approx(4 * np.mean(active))
    assert (t4["static"]["over"], t4["static"]["n"], t4["static"]["checks"]) == ("walks", "4", "6")
    st = read_csv(out / "stats.csv")
    ci = {r["group_a"]: r for r in st if r["what"] == "mean best speed"}
    assert (float(ci["static"]["ci_low_m_s"]), float(ci["static"]["ci_high_m_s"])) == pytest.approx(bootstrap_ci(static))
    pair = next(r for r in st if r["what"].startswith("difference"))
    assert (pair["group_a"], pair["group_b"], pair["n_a"], pair["n_b"]) == ("active", "static", "5", "4")
    assert float(pair["mann_whitney_u"]) == 0.0  # every active walk is slower
    assert float(pair["p_two_sided"]) == pytest.approx(2 / math.comb(9, 4))  # exact: the most extreme of C(9, 4) orderings
    assert (float(pair["ci_low_m_s"]), float(pair["ci_high_m_s"])) == pytest.approx(bootstrap_difference_ci(active, static))
    md = (out / "compare.md").read_text()
    sigma = pooled_std([static, active])[0]
    assert f"sigma = {sigma:.4f} m/s" in md and f"= {rewalks_for_difference(sigma)} re-walks per group" in md
    assert "| static | 4 | 0.320 +/- 0.091 | 0.220 +/- 0.091 | -0.100 +/- 0.000 | 0.400 / 0.240 |" in md  # predicted vs measured, best gait too
    assert (out / "predictions.csv").is_file()
    again = tmp_path / "again"
    run_compare([tmp_path / "static", tmp_path / "active"], again)
    assert (again / "stats.csv").read_text() == (out / "stats.csv").read_text()  # seeded: the same intervals


def test_elite_fallback_unfinished_and_by_key(tmp_path: Path) -> None:
    rig_session(tmp_path / "a", "nofoot", [0.05, 0.04], elite=[0.03, 0.035], gens=3)
    rig_session(tmp_path / "b", "nofoot", [0.02, 0.06], gens=2, finished=False)
    c = compare([tmp_path / "a", tmp_path / "b"], by="optimizer")
    (g,) = c.groups
    a, b = g.sessions
    assert a.best.source == "elite re-walks" and list(a.best.speed) == [0.03, 0.035]  # the best genome's later walks
    assert b.best.source == "best trial" and list(b.best.speed) == [0.06]
    assert c.unit == "sessions" and list(g.sample(c.unit)) == pytest.approx([0.0325, 0.06])
    out = tmp_path / "out"
    run_compare([tmp_path / "a", tmp_path / "b"], out, by="optimizer")
    md = (out / "compare.md").read_text()
    assert "Unfinished sessions, compared on what they have: " in md and "(1/3 generations)" in md and "(0/2 generations)" in md
    assert "generation 1 (unfinished)" in md
    assert "not re-walked: the best trial alone" in md


# -- the statistics against hand-computed cases ---------------------------------------------------


def test_bootstrap_matches_a_hand_computation() -> None:
    x = np.array([0.21, 0.25, 0.19, 0.27, 0.24])
    rng = np.random.default_rng(3)
    means = x[rng.integers(0, 5, (999, 5))].mean(axis=1)
    assert bootstrap_ci(x, seed=3, n_resamples=999) == pytest.approx(tuple(np.percentile(means, [2.5, 97.5])))
    a, b = np.array([0.21, 0.25, 0.19]), np.array([0.08, 0.10, 0.05, 0.07])
    rng = np.random.default_rng(3)
    ra, rb = a[rng.integers(0, 3, (999, 3))], b[rng.integers(0, 4, (999, 4))]  # a's resamples first, then b's
    diff = ra.mean(axis=1) - rb.mean(axis=1)
    assert bootstrap_difference_ci(a, b, seed=3, n_resamples=999) == pytest.approx(tuple(np.percentile(diff, [2.5, 97.5])))
    assert bootstrap_ci([0.3]) is None and bootstrap_difference_ci([0.3], b) is None


def test_mann_whitney_and_the_not_enough_walks_rule() -> None:
    t = rank_test([1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0])
    assert (t.u, t.n1, t.n2) == (0.0, 4, 4) and t.p == pytest.approx(2 / 70)  # C(8, 4) = 70 orderings, 2 as extreme
    t = rank_test([1.0, 3.0, 5.0, 7.0], [2.0, 4.0, 6.0, 8.0])
    assert t.u == 6.0  # pairs with a > b: 0 + 1 + 2 + 3
    assert t.p is not None and t.p > 0.5
    t = rank_test([1.0, 2.0], [3.0, 4.0])
    assert t.p is None and not t.enough and t.needed == 4  # 2 / C(4, 2) = 1/3 > 0.05
    assert "not enough walks" in t.describe() and "needs 4 per group" in t.describe()
    assert smallest_p(2, 2) == pytest.approx(1 / 3) and smallest_p(3, 3) == pytest.approx(0.1) and smallest_p(4, 4) == pytest.approx(2 / 70)
    assert walks_needed() == 4 and walks_needed(n_other=1) == 39  # 2 / (1 + n) <= 0.05
    assert rank_test([1.0], [2.0, 3.0, 4.0]).needed_smaller == walks_needed(n_other=3)


def test_power_calculation() -> None:
    # n = 2 (z_0.975 + z_0.8)^2 sigma^2 / delta^2 with z = 1.959964 and 0.841621
    z2 = (1.959964 + 0.841621) ** 2
    assert rewalks_for_difference(0.02) == math.ceil(2 * z2) == 16
    assert rewalks_for_difference(0.03) == math.ceil(2 * z2 * 0.03**2 / 0.02**2) == 36
    assert rewalks_for_difference(0.0) == 1
    assert pooled_std([[1.0, 2.0, 3.0], [2.0, 4.0], [5.0]]) == pytest.approx((math.sqrt(4 / 3), 3))
    assert pooled_std([[1.0]]) is None


# -- refusals: nothing written ----------------------------------------------------------------------


def test_mixed_trial_settings_are_refused_unless_allowed(twin_study: Path, tmp_path: Path) -> None:
    rig_session(tmp_path / "rig", "static", [0.2, 0.3], rewalks={1: [0.25, 0.27]}, periods=12)
    out = tmp_path / "out"
    with pytest.raises(UserError, match=r"periods 1 \(.*\) vs 12 \(.*rig\)") as exc:
        run_compare([twin_study / "active", tmp_path / "rig"], out)
    assert "--allow-mixed" in str(exc.value) and not out.exists()
    assert run_compare([twin_study / "active", tmp_path / "rig"], out, allow_mixed=True) == 0
    assert "**Mixed settings** (periods, walked by, warmup_periods differ" in (out / "compare.md").read_text()  # the twin vs the rig, too


def test_a_comparison_by_optimizer_refuses_groups_that_mix_morphologies(tmp_path: Path, capsys) -> None:
    """--by optimizer over a static and an active session would credit the optimizer with the feet: refused, as mixed settings are."""
    rig_session(tmp_path / "a", "static", [0.2, 0.3], rewalks={1: [0.25, 0.27]}, periods=12)
    rig_session(tmp_path / "b", "active", [0.1, 0.2], rewalks={1: [0.15, 0.17]}, periods=12)
    out = tmp_path / "out"
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--by", "optimizer", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert re.search(r"the sessions differ in more than their optimizer: morphology static \(\S*a\) vs active \(\S*b\)", err) and "--allow-mixed" in err
    assert not out.exists()
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--by", "optimizer", "--allow-mixed", "--out", str(out)]) == 0
    assert "**Mixed settings** (morphology differ" in (out / "compare.md").read_text()


def test_not_a_session_and_an_empty_group_are_refused(tmp_path: Path, capsys) -> None:
    (tmp_path / "empty").mkdir()
    out = tmp_path / "out"
    assert main(["compare", str(tmp_path / "empty"), "--out", str(out)]) == 2
    assert "is not a session" in capsys.readouterr().err and not out.exists()
    s = SessionSettings(morphology="active", robot="dynamixel", optimizer="random", pop=2, gens=1)
    with Journal.create(tmp_path / "hot", s, {"config": {}}) as j:
        j.add_trial(0, 0, np.full(genome_length(morphology("active")), 0.5), Outcome.failed(Invalid.OVERHEAT, "servo 3 above 70 C"))
    with pytest.raises(UserError, match="no valid trial: its group would be empty"):
        run_compare([tmp_path / "hot"], out)
    assert not out.exists()


def test_the_command_offers_the_keys_the_library_groups_by() -> None:
    from hilgait.commands import compare as command
    from hilgait.trials.app import compare as app

    assert command.GROUP_KEYS == app.GROUP_KEYS
