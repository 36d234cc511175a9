"""A fleet session's live view: a row per rig, keys for every rig or one, and a rig worker's own state and commands."""

from __future__ import annotations

from rich.console import Console

from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.trials.app.fleet import served_spec
from hilgait.trials.app.live import parse_key, render
from hilgait.trials.app.rigworker import RigWorker
from hilgait.trials.evaluation.fleet import RigState
from hilgait.trials.evaluation.view import SessionView


def test_the_view_shows_a_row_per_rig_with_what_it_walks() -> None:
    view = SessionView(title="hilgait: active, random, pop 4 x 2, 3 rigs", generations=2)
    rigs = [
        RigState("v1", "generation 1 slot 3", 41.0, 11.8, 12.5),
        RigState("v2", "resting (generation 1 slot 4)", 63.0, 11.6, 3725.0),
        RigState("v3", "stopped", float("nan"), float("nan"), 0.0),
    ]
    console = Console(width=100, record=True, color_system=None)
    console.print(render(view, rigs))
    lines = console.export_text().splitlines()
    row = {name: next(line for line in lines if f" {name} " in line) for name in ("v1", "v2", "v3")}
    assert "generation 1 slot 3" in row["v1"] and "41 C" in row["v1"] and "11.8 V" in row["v1"] and "0:00:12" in row["v1"]
    assert "resting (generation 1 slot 4)" in row["v2"] and "63 C" in row["v2"] and "1:02:05" in row["v2"]
    assert "stopped" in row["v3"] and " C" not in row["v3"]  # no telemetry yet: a dash, not a number
    assert [line.split()[1] for line in row.values()] == ["1", "2", "3"]  # the numbers its keys use ("2p": pause v2)
    assert "(all rigs; 2p: rig 2)" in lines[-1]


def test_a_key_acts_on_every_rig_and_a_number_then_a_key_on_that_rig() -> None:
    assert parse_key("p") == ("pause", None)
    assert parse_key("2p") == ("pause", 2) and parse_key("2 p") == ("pause", 2) and parse_key("12a") == ("abort", 12)
    assert parse_key("s") == ("skip", None) and parse_key("3r") == ("resume", 3)
    assert parse_key("0p") is None and parse_key("2") is None and parse_key("x") is None and parse_key("2x") is None


def test_a_rig_worker_takes_a_key_into_its_queue_and_says_what_it_walks() -> None:
    spec = served_spec(None, "w1", None, True, None, None)  # a virtual rig on simulated time, in this process
    worker = RigWorker(spec.name, spec.config, spec.choice)
    try:
        worker.use(spec.config.session.with_values(periods=2, warmup_periods=0))
        idle = worker.state()
        assert (idle.name, idle.doing) == ("w1", "idle")
        worker.command("s")
        assert list(worker.commands.queue) == ["skip"]
        worker.commands.get_nowait()
        seen: list[RigState] = []
        worker.evaluator.view.echo = lambda line: seen.append(worker.state())  # the rig's state as each of its log lines is said
        worker.command("p")
        worker.command("resume")  # the operator's pause, then resume, both before the trial starts: it obeys both, then walks
        walked = worker.walk([float(x) for x in default_genome(morphology(spec.config.session.morphology))], None, 0.0, "generation 1 slot 3")
        assert walked.outcome.valid, walked.outcome.reason
        doing = [s.doing for s in seen]
        assert "paused (generation 1 slot 3)" in doing and doing[-1] == "generation 1 slot 3", doing  # paused, then walking it
        after = worker.state()
        assert after.doing == "idle" and after.clock > idle.clock
        assert 5.0 < after.temperature_max < 90.0 and 9.0 < after.voltage < 14.0  # its latest telemetry (a virtual rig's)
    finally:
        worker.close()
    assert worker.state().doing == "stopped"
