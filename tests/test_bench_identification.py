"""The servo bench (``twin record --bench``): recorded lifted with the hub locked, fitted alone, refused when the robot was not lifted."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hilgait.cli import main
from hilgait.morphology import morphology
from hilgait.sim_twin.fit import FitSpec, fit, load_logs
from hilgait.sim_twin.fit.replay import make_twin, replay
from hilgait.sim_twin.outside.robot import OutsideRobot
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.reality import load_reality
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trial.bench import WORLD, bench_design, check_bench, foot_depth, run_bench_trial
from hilgait.trial.log import LogError, TrialRecord, load_log, save_npz
from hilgait.trials.app.servo_bench import QUICK, SimulatedBench, simulated_bench

OUTSIDE = Path(__file__).resolve().parents[1] / "examples" / "reality" / "outside.toml"
NOFOOT = morphology("nofoot")
# A rig whose servos are late and soft
LATE = TwinPhysics(servo="ax18").with_values(**{"ax18.latency_s": 0.02, "ax18.compliance_slope_ticks": 64.0})


def _save(records: list[TrialRecord], folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i, r in enumerate(records):
        save_npz(r, folder / f"bench-{i:03d}.npz")
    return folder


def test_the_lifted_world_holds_the_hub_and_keeps_the_feet_off_the_floor() -> None:
    for robot in (TwinRobot(NOFOOT, LATE, lifted=True), OutsideRobot(NOFOOT, load_reality(OUTSIDE), lifted=True)):  # type: ignore[arg-type]
        trials = bench_design(NOFOOT, **QUICK)
        robot.reset(trials[0].goals[0])
        recs = [run_bench_trial(SimulatedBench(robot), robot.odometer, t) for t in trials[:2]]
        for rec in recs:
            assert rec.header["world"] == WORLD and rec.header["bench"]["joint"] == "left_hip"
            assert np.abs(rec.arc - rec.arc[0]).max() < 1e-3 and np.abs(rec.pitch).max() < 0.01  # m, rad: the hub held
            assert (foot_depth(NOFOOT, rec.q.astype(float)) > NOFOOT.stance_height + 0.02).mean() > 0.5  # the legs hang below the floor line
            assert np.isfinite(rec.load).all()  # every load read in process
            check_bench(rec, "log", NOFOOT)
        robot.close()


def test_every_bench_goal_is_inside_the_joint_limits() -> None:
    for name in ("nofoot", "static", "active"):
        m = morphology(name)
        trials = bench_design(m, joints=m.joint_names)
        goals = np.concatenate([t.goals for t in trials])
        assert (goals >= np.asarray(m.lower)).all() and (goals <= np.asarray(m.upper)).all()
        assert {t.joint for t in trials} == set(m.joint_names) and {t.kind for t in trials} == {"step", "chirp"}
        assert sum(t.duration_s for t in bench_design(m)) < 90.0  # the default bench: about a minute of logged servo time


@pytest.mark.slow  # a fit: ~8 s of CPU
def test_a_bench_fit_recovers_the_servos_latency_with_the_body_out_of_the_way() -> None:
    late = TwinPhysics(servo="ax18").with_values(**{"ax18.latency_s": 0.02})
    records = simulated_bench(NOFOOT, late, bench_design(NOFOOT, **QUICK))
    report = fit(records, [f"bench-{i}" for i in range(len(records))], FitSpec(params=("ax18.latency_s",), evaluations=12, workers=1, seed=3),
                 TwinPhysics(servo="ax18"))
    assert report.physics.ax18.latency_s == pytest.approx(0.02, abs=0.004)  # from 0
    assert report.best().validation["loss"] < report.default["loss"] / 4
    # replayed lifted under each log's limits, the rig's own physics follows its bench log (from rest at the logged start: not bit for bit)
    twin = make_twin(NOFOOT, late, lifted=True)
    r = replay(twin, records[0])
    twin.close()
    assert r.q_rms < math.radians(1.5) and r.load_n == np.isfinite(records[0].load).sum()


@pytest.mark.slow  # a fit: ~5 s of CPU
def test_twin_fit_with_one_parameter_runs_a_one_dimensional_cma_es(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _save(simulated_bench(NOFOOT, LATE, bench_design(NOFOOT, **QUICK)), tmp_path / "bench")
    out = tmp_path / "servo.toml"
    args = ["twin", "fit", str(folder), "--out", str(out), "--params", "ax18.latency_s", "--evaluations", "10", "--workers", "1", "--quiet"]
    assert main(args) == 0  # pycma used to crash here ("dimension needed")
    fitted = tomllib.loads(out.read_text())
    assert set(fitted["fit"]["params"]) == {"ax18.latency_s"}
    printed = capsys.readouterr().out
    assert "twin written to" in printed and "held-out bench trials" in printed and "joint tracking RMS" in printed
    assert "speed" not in printed and "repeatability" not in printed  # a bench log has no hub speed: no rows of zeros


@pytest.mark.slow  # a bench through the real driver, then a fit: ~9 s of CPU
def test_twin_record_bench_on_the_virtual_rig_then_a_servo_fit_from_its_logs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    reality = tmp_path / "late.toml"
    from hilgait.sim_twin.physics import save_physics

    save_physics(LATE, reality)
    out = tmp_path / "bench"
    assert main(["twin", "record", "--bench", "--quick", "--dry-run", "--morphology", "nofoot", "--reality", str(reality), "--out", str(out)]) == 0
    logs = sorted(out.glob("bench-*.npz"))
    assert len(logs) == len(bench_design(NOFOOT, **QUICK))
    rec = load_log(logs[0])
    assert rec.header["world"] == WORLD and rec.header["source"]["robot"] == "bench"
    assert np.isfinite(rec.load).any() and np.isnan(rec.load).any()  # the driver reads one servo's load a tick
    records, _, _ = load_logs(logs)  # the checks pass: lifted, hub locked
    assert len(records) == len(logs)
    servo = tmp_path / "servo.toml"
    fit_args = ["twin", "fit", str(out), "--out", str(servo), "--params", "ax18.latency_s", "--evaluations", "8", "--workers", "1", "--quiet"]
    assert main(fit_args) == 0
    assert tomllib.loads(servo.read_text())["servo"] == "ax18"
    assert "bench logs written to" in capsys.readouterr().out


def _floor_bench(lock_hub: bool) -> list[TrialRecord]:
    """The bench walked by a robot standing on the floor (the outside rig's walking world), its hub free or clamped."""
    robot = OutsideRobot(NOFOOT, load_reality(OUTSIDE), lifted=lock_hub)
    if lock_hub:  # an operator who clamped the hub but did not lift the robot: the locked rig's floor back under its feet
        robot.model.geom_pos[robot.model.geom("floor").id, 2] = 0.0
    trials = bench_design(NOFOOT, **QUICK)
    robot.reset(trials[0].goals[0])
    return [run_bench_trial(SimulatedBench(robot), robot.odometer, t) for t in trials[:2]]


def test_a_bench_log_of_a_robot_standing_on_the_floor_is_refused_naming_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    touched = _floor_bench(lock_hub=True)
    with pytest.raises(LogError, match="feet touched the floor"):
        check_bench(touched[0], "bench-000.npz", NOFOOT)
    folder = _save([*simulated_bench(NOFOOT, LATE, bench_design(NOFOOT, **QUICK)), touched[1]], tmp_path / "bench")
    bad = sorted(folder.glob("*.npz"))[-1]
    assert main(["twin", "fit", str(folder), "--out", str(tmp_path / "servo.toml"), "--params", "ax18.latency_s", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "feet touched the floor" in err and "lift the robot" in err
    assert not (tmp_path / "servo.toml").exists()


def test_a_bench_log_whose_hub_moved_is_refused() -> None:
    moved = [r for r in _floor_bench(lock_hub=False) if np.abs(r.arc - r.arc[0]).max() > 0.005]
    assert moved, "the hub of a robot kicking the floor should move"
    with pytest.raises(LogError, match="hub moved") as info:
        check_bench(moved[0], "bench-007.npz", NOFOOT)
    assert "bench-007.npz" in str(info.value) and "lock the hub" in info.value.hint


def test_bench_flags_are_refused_without_bench_and_the_bench_without_a_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["twin", "record", "--dry-run", "--quick"]) == 2
    assert "--bench" in capsys.readouterr().err
    assert main(["twin", "record", "--bench"]) == 2  # the robot needs its config
    assert "give --config rig.toml" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "bench-000.npz").write_bytes(b"")
    assert main(["twin", "record", "--bench", "--dry-run", "--out", str(tmp_path / "full")]) == 2  # never over another bench's logs
    assert "not empty" in capsys.readouterr().err


def _walks(n: int) -> list[TrialRecord]:
    from hilgait.gait.genome import genome_length
    from hilgait.optimizer.design import latin_hypercube
    from hilgait.sim_twin.fit import LoggedReality
    from hilgait.trial.plan import TrialConfig

    rig = LoggedReality("nofoot", TrialConfig(periods=2, warmup_periods=1), LATE)
    try:
        return [rig.walk(g).log for g in latin_hypercube(n, genome_length(NOFOOT), np.random.default_rng(4))]  # type: ignore[misc]
    finally:
        rig.close()


@pytest.mark.slow  # two fits: ~6 s of CPU
def test_twin_fit_bench_and_walk_stages_itself(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench = _save(simulated_bench(NOFOOT, LATE, bench_design(NOFOOT, **QUICK)), tmp_path / "bench")
    walk = tmp_path / "walk"
    walk.mkdir()
    for i, r in enumerate(_walks(6)):
        save_npz(r, walk / f"trial-{i}.npz")
    out = tmp_path / "twin.toml"
    args = ["twin", "fit", str(bench), str(walk), "--out", str(out), "--evaluations", "6", "--workers", "1", "--quiet", "--ensemble", "0", "--force"]
    assert main([*args, "--params", "ax18.latency_s,hub.yaw_coulomb_nm"]) == 0
    printed = capsys.readouterr().out
    assert "stage 1 of 2: the servo on the bench (8 logs, --params ax18.latency_s)" in printed
    assert "stage 2 of 2: the rest on the walks, the servo fixed (6 logs, --params hub.yaw_coulomb_nm)" in printed
    twin = tomllib.loads(out.read_text())
    assert set(twin["fit"]["params"]) == {"hub.yaw_coulomb_nm"} and twin["servo"] == "ax18"
    assert twin["ax18"]["latency_s"] > 0.0  # the bench's latency, kept through the walking stage
    assert main([*args, "--params", "ax18.latency_s"]) == 2  # two stages need constants for each
    assert "give some of each" in capsys.readouterr().err
