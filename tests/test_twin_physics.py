"""The twin's physics as data (issue 10 s1, s5): the default is the twin as it was (to last-bit noise); the ax18 servo law
holds a load with the compliance it documents and acts a latency late; a reality rig varies per trial,
reproducibly; twin and reality files round-trip, are refused by key, and a session keeps its physics."""

from __future__ import annotations

import hashlib
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from journal_probe import cut_after

from hilgait.cli import main
from hilgait.gait.genome import default_genome, genome_length
from hilgait.morphology import AX18_TICK_RAD, morphology
from hilgait.sim_twin.evaluate import RealityEvaluator, TwinEvaluator
from hilgait.sim_twin.physics import TwinPhysics, load_physics, physics_from_setting, physics_setting, save_physics
from hilgait.sim_twin.twin import PHYSICS_HZ, StepHook, TwinRobot, pybullet
from hilgait.trial.plan import TrialConfig
from hilgait.trials.evaluation.twin import make_evaluator
from hilgait.trials.session.config import ConfigError, parse_config
from hilgait.trials.session.journal import Journal

REALITY = Path(__file__).resolve().parents[1] / "examples" / "reality"
SHORT = TrialConfig(periods=2, warmup_periods=1)

# Computed with the twin before TwinRobot took a TwinPhysics (commit 59ae21b, unmodified twin.py), TrialConfig()
# (2 warm-up + 12 scored periods), on the development machine: morphology -> (genome, fitness and distance as float.hex).
BEFORE = {
    "nofoot": (0, "0x1.5accaacb369c0p+9", "0x1.c11bbf1c31c90p+2"),  # default genome
    "static": (1, "0x1.14ac8d72dc0ffp+9", "0x1.67d274f2af166p+2"),  # first of default_rng(7).random(n)
    "active": (2, "0x1.106248d608ca7p+9", "0x1.620b16f773fa6p+2"),  # second
}
# PyBullet and numpy floats differ in the last bits between CPUs (libm and SIMD kernels are chosen at run time).
# Measured on these trials: one ulp on ground friction, hub friction, damping or gain, or on every joint velocity
# after every physics step, moves fitness and distance by <= 2e-13 relative; 1 % on any of those constants
# (or +1 % body mass, +10 % hub friction) moves them by >= 3e-5. So 1e-9 relative: noise passes, a change fails.
REL = 1e-9
# The same commit: read() positions, velocities and hub angles over 300 ticks of command() with per-joint speed
# caps, torque limits and half the servos torque-off (the per-joint PyBullet path), stored in tests/data (never
# re-recorded: it is the old twin); the sha256 the test compared before is kept as the file's fingerprint.
COMMAND_PATH = Path(__file__).parent / "data" / "twin_command_path.npz"
BEFORE_COMMAND_PATH = "9018f7e0ba3d669e71a66b260e1006a7686dd8c252e70f8b697f3050331cb694"
# Measured on this trace, the same last-bit perturbations move velocities by <= 1.6e-10 rad/s, hub angles by
# <= 6e-13 rad and no position read off its tick; 1 % on a torque limit, speed cap, friction, damping or gain
# moves velocities by >= 0.6 rad/s, hub angles by >= 4.8e-3 rad and >= 56 reads by a tick (5.1e-3 rad).
COMMAND_ATOL = {"position": 1e-9, "velocity": 1e-6, "hub": 1e-9}


def _genome(name: str, k: int) -> np.ndarray:
    m = morphology(name)
    rng = np.random.default_rng(7)
    genomes = [default_genome(m)] + [rng.random(genome_length(m)) for _ in range(2)]
    return genomes[k]


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_the_default_physics_walks_as_the_twin_did_before(name: str) -> None:
    k, fitness, distance = BEFORE[name]
    for physics in (TwinPhysics(), load_physics_text(name)):
        evaluator = TwinEvaluator(name, TrialConfig(), physics=physics)
        r = evaluator(_genome(name, k))
        evaluator.close()
        assert (r.fitness, r.distance) == pytest.approx((float.fromhex(fitness), float.fromhex(distance)), rel=REL)


def load_physics_text(name: str) -> TwinPhysics:
    """A twin file that spells out the defaults is the default twin too (a file, not just the dataclass)."""
    return physics_from_setting(TwinPhysics().to_dict(), name)


def _digest(trace: dict[str, np.ndarray]) -> str:
    """The sha256 the old test took: each tick's positions, velocities and hub angles, as float64 bytes."""
    h = hashlib.sha256()
    for q, qd, hub in zip(trace["position"], trace["velocity"], trace["hub"]):
        h.update(q.tobytes() + qd.tobytes() + hub.tobytes())
    return h.hexdigest()


def test_the_command_path_is_unchanged() -> None:
    with np.load(COMMAND_PATH) as data:
        before = {name: data[name] for name in COMMAND_ATOL}
    assert _digest(before) == BEFORE_COMMAND_PATH  # the file is the trace the old twin gave
    m = morphology("static")
    tw = TwinRobot(m)
    got: dict[str, list[np.ndarray]] = {name: [] for name in COMMAND_ATOL}
    n = len(m.joint_names)
    for step in range(300):
        t = step / 100
        goal = 0.3 * np.sin(2 * np.pi * t + np.arange(n))
        if step < 100:
            tw.command(goal, enabled=True, torque_limit=1.2, speed_limit=4.0)
        elif step < 150:
            tw.command(goal, enabled=np.arange(n) % 2 == 0)
        elif step < 200:
            tw.command(goal, enabled=True, speed_limit=np.inf, torque_limit=1.8)
        else:
            tw.write(goal)
        tw.step_until(t + 0.01)
        s = tw.read()
        got["position"].append(s.position)
        got["velocity"].append(s.velocity)
        got["hub"].append(np.array(tw.hub_angles()))
    tw.close()
    for name, atol in COMMAND_ATOL.items():
        np.testing.assert_allclose(np.array(got[name]), before[name], rtol=0, atol=atol, err_msg=name)


# -- the ax18 law ----------------------------------------------------------------------------------------

HELD = np.array([math.pi / 2, 0.0, math.pi / 2, 0.0])  # nofoot: both legs straight out forward, feet off the ground
LIMIT = 0.6  # N m: a soft torque limit, so the hip's load needs a large error


def _held(physics: TwinPhysics) -> TwinRobot:
    tw = TwinRobot(morphology("nofoot"), physics)
    tw.reset(HELD)
    tw.command(HELD, enabled=True, torque_limit=LIMIT)
    tw.step_until(3.0)  # settled: the beam on its pitch stop, the legs still
    return tw


def _gravity_torque(tw: TwinRobot) -> np.ndarray:
    """The servo joints' static load from PyBullet's inverse dynamics at the pose reached (no contact: feet in the air)."""
    body, cid = tw._body, tw._cid
    joints = range(pybullet.getNumJoints(body, physicsClientId=cid))
    movable = [j for j in joints if pybullet.getJointInfo(body, j, physicsClientId=cid)[2] != pybullet.JOINT_FIXED]
    q = [pybullet.getJointState(body, j, physicsClientId=cid)[0] for j in movable]
    tau = pybullet.calculateInverseDynamics(body, q, [0.0] * len(q), [0.0] * len(q), physicsClientId=cid)
    return np.array([tau[movable.index(j)] for j in tw._joints])


@pytest.mark.parametrize("slope, backlash", [(32.0, 0.0), (64.0, 0.0), (32.0, 1.0)])
def test_the_ax18_law_holds_a_load_with_the_steady_error_its_compliance_gives(slope: float, backlash: float) -> None:
    physics = TwinPhysics(servo="ax18").with_values(**{"ax18.compliance_slope_ticks": slope, "ax18.backlash_deg": backlash})
    tw = _held(physics)
    state = tw.joint_state()
    assert np.abs(state.velocity).max() < 1e-6
    load = _gravity_torque(tw)
    assert abs(load[0]) > 0.2  # the hip holds the leg out: a real load
    error_ticks = np.abs(tw.commanded.goal - state.position) / AX18_TICK_RAD
    a = physics.ax18
    # |e| = margin + backlash/2 + slope (tau / L - punch) / (1 - punch), in ticks, from the load alone
    half_gap = math.radians(a.backlash_deg) / 2 / AX18_TICK_RAD
    predicted = a.compliance_margin_ticks + half_gap + a.compliance_slope_ticks * (np.abs(load) / LIMIT - a.punch_fraction) / (1 - a.punch_fraction)
    assert error_ticks == pytest.approx(predicted, abs=0.05)
    assert state.effort == pytest.approx(load, abs=1e-3)  # the servo reports the torque it pushes
    tw.close()
    stiff = _held(TwinPhysics())
    assert np.abs(stiff.commanded.goal - stiff.joint_state().position).max() / AX18_TICK_RAD < 0.05  # today's servo: no compliance
    stiff.close()


def _onset(physics: TwinPhysics) -> float:
    """Sim time from writing a 0.2 rad hip step to the first physics step at which the hip has moved 1 mrad."""
    tw = _held(physics)
    seen: list[tuple[float, float]] = []
    tw.add_step_hook(StepHook(after=lambda t: seen.append((t, tw.joint_state().position[0]))))
    before, t_write = tw.joint_state().position[0], tw.sim_time
    goal = HELD.copy()
    goal[0] += 0.2
    tw.write(goal)
    tw.step_until(t_write + 0.2)
    tw.close()
    return next(t for t, q in seen if q - before > 1e-3) - t_write


@pytest.mark.parametrize("latency", [0.0125, 0.025, 0.05])
def test_the_ax18_law_acts_on_a_goal_its_latency_late(latency: float) -> None:
    base = TwinPhysics(servo="ax18")
    prompt, late = _onset(base), _onset(base.with_values(**{"ax18.latency_s": latency}))
    assert prompt <= 2 / PHYSICS_HZ  # the step after the write
    assert late - prompt == pytest.approx(latency, abs=1e-9)  # latency on the physics grid (multiples of 1/240 s here)


def test_torque_off_joints_get_no_torque_under_the_ax18_law() -> None:
    tw = TwinRobot(morphology("nofoot"), TwinPhysics(servo="ax18"))
    tw.reset(HELD)
    tw.command(HELD, enabled=np.array([True, True, False, False]), torque_limit=LIMIT)
    tw.step_until(1.0)
    effort = tw.read().effort
    assert effort[2:].tolist() == [0.0, 0.0] and abs(effort[0]) > 0.1
    assert tw.joint_state().position[2] < HELD[2] - 0.2  # the limp hip let its leg fall (to the ground)
    tw.close()


# -- per-trial variation -------------------------------------------------------------------------------


def test_a_reality_rig_walks_the_same_genome_differently_each_trial_and_reproducibly_for_a_seed() -> None:
    soft = load_physics(REALITY / "soft.toml")
    genome = default_genome(morphology("static"))
    first = RealityEvaluator("static", SHORT, soft)
    walks = [first(genome).fitness for _ in range(3)]
    first.close()
    assert len(set(walks)) == 3  # the same genome never scores the same twice
    again = RealityEvaluator("static", SHORT, soft)
    assert [again(genome).fitness for _ in range(3)] == walks  # ...but the same sequence for the same seed
    assert again(genome, trial=2).fitness == walks[1]  # a trial's number decides its draw
    again.close()
    other = RealityEvaluator("static", SHORT, soft.with_values(**{"variation.seed": 2}))
    assert other(genome).fitness != walks[0]
    other.close()
    # the twin (no variation) walks it the same every time, whatever the trial's number
    twin = TwinEvaluator("static", SHORT)
    assert twin(genome, 1).fitness == twin(genome, 7).fitness
    twin.close()


def test_a_new_trial_in_place_draws_what_a_reset_draws() -> None:
    soft = load_physics(REALITY / "heavy.toml")
    a, b = TwinRobot(morphology("active"), soft), TwinRobot(morphology("active"), soft)
    a.reset(None, trial=5)
    b.new_trial(5)
    da, db = a.trial_draw, b.trial_draw
    assert (da.trial, da.ground_friction, da.hub_friction, da.torque.tolist()) == (db.trial, db.ground_friction, db.hub_friction, db.torque.tolist())
    assert da.ground_friction != 1.0 and (da.torque < 1.0).all() and (da.torque >= 0.1).all()
    b.new_trial()
    assert b.trial == 6 and b.trial_draw.ground_friction != da.ground_friction
    a.close()
    b.close()


def test_reading_noise_is_seeded_and_stays_on_the_tick_grid() -> None:
    noisy = TwinPhysics().with_values(**{"noise.position_ticks": 2.0})
    reads = []
    for _ in range(2):
        tw = TwinRobot(morphology("nofoot"), noisy)
        tw.reset(HELD, trial=3)
        tw.step_until(0.05)
        r, truth = tw.read().position, tw.joint_state().position
        assert tw.read().position.tolist() == r.tolist()  # one draw per physics step
        reads.append(r)
        tw.close()
    assert reads[0].tolist() == reads[1].tolist()
    assert np.allclose(reads[0] / AX18_TICK_RAD, np.rint(reads[0] / AX18_TICK_RAD)) and np.abs(reads[0] - truth).max() > AX18_TICK_RAD


@pytest.mark.slow  # a process pool: spawns take seconds of CPU
def test_a_reality_rig_draws_by_trial_number_on_any_backend() -> None:
    soft = load_physics(REALITY / "soft.toml")
    genomes = [default_genome(morphology("nofoot"))] * 4
    results = []
    for workers in (1, 2):
        ev = make_evaluator("nofoot", SHORT, workers=workers, physics=soft, first_trial=10)
        results.append([o.result.fitness for o in ev.evaluate(genomes)])
        ev.close()
    assert results[0] == results[1] and len(set(results[0])) == 4


# -- files, config, CLI, journal ------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["soft", "stiff-laggy", "heavy"])
def test_the_reality_files_load_round_trip_and_differ_from_the_twin(tmp_path: Path, name: str) -> None:
    physics = load_physics(REALITY / f"{name}.toml", "reality")
    assert physics.servo == "ax18" and physics.variation.seed > 0 and physics.variation.hub_friction > 0
    save_physics(physics, tmp_path / "copy.toml")
    assert load_physics(tmp_path / "copy.toml") == physics
    assert physics_from_setting(physics_setting(physics)) == physics  # as a session stores it
    assert physics_setting(TwinPhysics()) == {} and physics_from_setting({}) == TwinPhysics()


def test_a_bad_twin_or_reality_file_is_one_clear_error_naming_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('servo = "ax18"\n[ax18]\nlatency_s = 0.5\n')
    typo = tmp_path / "typo.toml"
    typo.write_text('[contact]\nground_frction = 0.7\n')
    out = tmp_path / "session"
    assert main(["evolve", "--twin", str(bad), "--pop", "4", "--gens", "1", "--workers", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--twin" in err and "[ax18].latency_s: 0.5 is outside" in err and not out.exists()
    assert main(["play", "--twin", str(typo)]) == 2
    assert "unknown key 'ground_frction'" in capsys.readouterr().err
    assert main(["dry-run", "--reality", str(bad), "--out", str(out), "--no-live"]) == 2
    err = capsys.readouterr().err
    assert "--reality" in err and "[ax18].latency_s" in err and not out.exists()
    assert main(["virtual-bus", "--reality", str(tmp_path / "missing.toml")]) == 2
    assert "reality file" in capsys.readouterr().err
    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nrobot = "twin"\n[twin]\nfile = "{bad}"\n')
    assert main(["evolve", "--config", str(config), "--out", str(out), "--no-live"]) == 2
    assert f"{config}: [twin].file: {bad}: [ax18].latency_s" in capsys.readouterr().err and not out.exists()


def test_the_rig_config_takes_a_twin_table_and_names_its_keys() -> None:
    assert parse_config({"twin": {"file": "twin.toml"}}).twin.file == "twin.toml"
    with pytest.raises(ConfigError, match=r"\[twin\]: unknown key 'fil' \(did you mean 'file'\?\)"):
        parse_config({"twin": {"fil": "x"}}, "rig.toml")
    with pytest.raises(ConfigError, match=r"\[twin\]\.file: must be str"):
        parse_config({"twin": {"file": 3}}, "rig.toml")
    with pytest.raises(ConfigError, match=r"\[session\]: unknown key 'twin_physics'"):
        parse_config({"session": {"twin_physics": {}}}, "rig.toml")  # the physics comes from [twin].file only


def test_evolve_on_a_twin_file_stores_its_physics_and_resumes_exactly_without_the_file(tmp_path: Path) -> None:
    twin = tmp_path / "twin.toml"
    twin.write_text((REALITY / "soft.toml").read_text())  # with variation: a resume must number its trials as the first run did
    physics = load_physics(twin)
    args = ["--morphology", "nofoot", "--optimizer", "random", "--pop", "4", "--gens", "2", "--periods", "1", "--warmup", "0", "--workers", "1"]
    assert main(["evolve", *args, "--twin", str(twin), "--out", str(tmp_path / "full")]) == 0
    assert main(["evolve", *args, "--twin", str(twin), "--out", str(tmp_path / "cut")]) == 0
    assert main(["evolve", *args, "--out", str(tmp_path / "default")]) == 0
    with Journal.open(tmp_path / "cut") as journal:
        assert physics_from_setting(journal.settings.twin_physics) == physics
    with Journal.open(tmp_path / "default") as journal:
        assert journal.settings.twin_physics == {}
    cut_after(tmp_path / "cut", 5)  # a crash in generation 1, after its first trial
    twin.unlink()
    assert main(["evolve", "--resume", str(tmp_path / "cut"), "--twin", str(twin)]) == 2  # the session's own physics only

    def rows(name: str) -> list[tuple]:
        con = sqlite3.connect(tmp_path / name / "journal.sqlite")
        try:
            return con.execute("SELECT generation, slot, genome, fitness, distance FROM trials ORDER BY id").fetchall()
        finally:
            con.close()

    assert main(["evolve", "--resume", str(tmp_path / "cut"), "--workers", "1"]) == 0
    assert rows("cut") == rows("full") and len(rows("full")) == 8
    assert [r[3] for r in rows("default")] != [r[3] for r in rows("full")]  # the file's physics is what walked


@pytest.mark.slow  # three small studies: ~6 s of CPU
def test_a_study_folder_run_on_another_twin_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    twin = tmp_path / "twin.toml"
    save_physics(TwinPhysics(servo="ax18"), twin)
    args = ["study", "--pop", "4", "--gens", "1", "--seeds", "1", "--morphologies", "nofoot", "--workers", "1", "--out", str(tmp_path / "study")]
    assert main([*args, "--twin", str(twin)]) == 0
    capsys.readouterr()
    assert main(args) == 2  # the default twin is another twin
    err = capsys.readouterr().err
    assert "was run on another twin (ax18 servo law" in err and "--twin" in err
    assert main([*args, "--twin", str(twin)]) == 0  # the same twin: resumed (finished: re-exported)


def test_the_virtual_rig_process_builds_its_twin_from_the_reality_physics() -> None:
    from hilgait.sim_twin.pty_rig import start_rig

    with pytest.raises(RuntimeError, match="physics must be a TwinPhysics"):  # what start_rig sends is what the rig process builds on
        start_rig("nofoot", physics={"servo": "ax18"}, timeout_s=30.0)  # type: ignore[arg-type]
    with start_rig("nofoot", physics=load_physics(REALITY / "soft.toml")) as rig:
        rig.new_trial()
        assert len(rig.truth().q) == 4


def test_a_dry_run_on_a_reality_file_stores_it_and_its_resume_faces_the_same_rig(tmp_path: Path) -> None:
    from hilgait.trials.app.physics_files import REALITY as META
    from hilgait.trials.app.physics_files import stored_reality

    out = tmp_path / "dry"
    argv = ["dry-run", "--reality", str(REALITY / "soft.toml"), "--morphology", "nofoot", "--optimizer", "random", "--pop", "2", "--gens", "1",
            "--periods", "1", "--warmup", "0", "--rewalk", "0", "--no-live", "--out", str(out)]
    assert main(argv) == 0
    with Journal.open(out) as journal:
        assert stored_reality(journal) == load_physics(REALITY / "soft.toml")
        assert journal.meta(META)["servo"] == "ax18" and journal.count_trials()[0] >= 2
        assert journal.settings.twin_physics == {}  # the optimizer's twin is another matter
    cut_after(out, 1)  # a crash after the first trial: the resume opens the virtual rig again
    assert main(["evolve", "--resume", str(out), "--no-live"]) == 0  # the stored reality read back, the second trial walked on it
    with Journal.open(out) as journal:
        assert journal.count_trials()[0] == 2
