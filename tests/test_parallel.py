"""Backends: serial, a local process pool and a local 2-CPU Ray cluster give identical sessions; Ray hands out
genomes pull-based (one slow actor does not hold the batch); a ``--ray`` address with no head is refused at once."""

from __future__ import annotations

import contextlib
import os
import socket
import socketserver
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hilgait.cli import main
from hilgait.errors import UserError
from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.sim_twin.physics import load_physics
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import TrialResult
from hilgait.trials.evaluation.twin import PoolEvaluator, RayEvaluator, SerialEvaluator, _RayWorker, check_ray_address, make_evaluator, ray_endpoint
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import run_session
from hilgait.trials.session.settings import SessionSettings

REALITY = Path(__file__).resolve().parents[1] / "examples" / "reality"

SETTINGS = SessionSettings(morphology="active", optimizer="ga", pop=8, gens=2, seed=5, periods=2, warmup_periods=1)


def session(tmp_path, name, evaluator):
    with Journal.create(tmp_path / name, SETTINGS) as journal:
        try:
            state = run_session(journal, evaluator).state()
        finally:
            evaluator.close()
        trials = sorted(journal.trial_results())
    return state, trials


@pytest.mark.realtime  # a local Ray (the module's)
def test_serial_pool_and_ray_give_identical_results(tmp_path: Path, local_ray: str) -> None:
    """The Ray evaluator joins the Ray already running in this process (the module's), as it would a session's."""
    config = SETTINGS.trial_config()
    serial = session(tmp_path, "serial", SerialEvaluator("active", config))
    pool = session(tmp_path, "pool", PoolEvaluator("active", config, workers=2))
    ray = session(tmp_path, "ray", RayEvaluator("active", config, workers=2))
    assert serial == pool == ray
    assert len(serial[1]) == 16 and len({t[3].fitness for t in serial[1]}) > 4  # real, varied trials


def test_pool_yields_in_index_order_with_more_workers_than_work():
    g = np.random.default_rng(1).random((3, 6))
    config = SETTINGS.trial_config()
    pool, serial = PoolEvaluator("nofoot", config, workers=3), SerialEvaluator("nofoot", config)
    try:
        assert [o.result for o in pool.evaluate(g)] == [o.result for o in serial.evaluate(g)]
    finally:
        pool.close()
        serial.close()


def test_make_evaluator_choices_and_bad_workers():
    config = SETTINGS.trial_config()
    e = make_evaluator("nofoot", config, workers=1)
    assert isinstance(e, SerialEvaluator)
    e.close()
    with pytest.raises(UserError, match="--workers must be >= 1"):
        make_evaluator("nofoot", config, workers=0)


# -- Ray: pull-based dispatch ----------------------------------------------------------------------------


def gated_worker(folder: Path, held: int, others: int) -> type:
    """A ``_RayWorker`` that notes who walked each trial (``folder/<trial>`` holds the actor's pid) and holds trial
    ``held`` until the ``others`` other trials are walked (120 s at most). Dispatched pull-based, the other actor walks
    them all meanwhile; assigned round robin up front, the held actor's own later trials wait behind it."""

    class Gated(_RayWorker):
        def evaluate(self, genome: np.ndarray, trial: int) -> TrialResult:
            result = super().evaluate(genome, trial)
            deadline = time.monotonic() + 120.0
            while trial == held and len(list(folder.iterdir())) < others and time.monotonic() < deadline:
                time.sleep(0.05)
            (folder / str(trial)).write_text(str(os.getpid()))
            return result

    return Gated


@pytest.fixture(scope="module")
def local_ray() -> Iterator[str]:
    """A local Ray of 2 CPUs for this module's tests (one start-up, ~10-20 s), started as ``--ray`` without an address
    starts one: its GCS address, on loopback (tests/test_fleet.py checks every socket of such a cluster)."""
    import ray

    from hilgait.trials.evaluation.twin import init_ray

    init_ray(2, None)
    try:
        address = ray.get_runtime_context().gcs_address
        assert address.startswith("127.0.0.1:"), address
        yield address
    finally:
        ray.shutdown()


@pytest.mark.realtime  # a local Ray
def test_ray_hands_the_next_genome_to_the_free_actor_and_yields_in_slot_order(tmp_path: Path, local_ray: str) -> None:
    """One actor is held on the batch's first trial: the other walks the remaining seven, and the outcomes come out in
    slot order, trial numbers fixed per slot (the soft reality's per-trial variation makes each number's walk differ),
    exactly as the serial backend walks them (the same machine, the same run)."""
    config, soft = TrialConfig(periods=2, warmup_periods=1), load_physics(REALITY / "soft.toml")
    genomes = [default_genome(morphology("nofoot"))] * 8
    walkers = tmp_path / "walkers"
    walkers.mkdir()

    class HeldRay(RayEvaluator):
        worker = gated_worker(walkers, held=10, others=7)

    serial = SerialEvaluator("nofoot", config, physics=soft, first_trial=10)
    ray = HeldRay("nofoot", config, workers=2, physics=soft, first_trial=10)
    try:
        expected = [o.result for o in serial.evaluate(genomes)]
        assert [o.result for o in ray.evaluate(genomes)] == expected
        assert ray.next_trial == 18
    finally:
        serial.close()
        ray.close()
    assert len({r.fitness for r in expected if r is not None}) == 8  # every trial number walks differently
    walker = {int(f.name): f.read_text() for f in walkers.iterdir()}
    assert sorted(walker) == list(range(10, 18))
    assert {walker[t] for t in range(11, 18)} == {walker[11]} != {walker[10]}  # the free actor walked all the rest


# -- Ray: an address with no head ----------------------------------------------------------------------------


def test_ray_addresses_are_host_and_port() -> None:
    assert ray_endpoint("10.0.0.5:6379") == ("10.0.0.5", 6379)
    assert ray_endpoint("ray://head.lab:10001") == ("head.lab", 10001)
    assert ray_endpoint("[::1]:6379") == ("::1", 6379)
    assert ray_endpoint("auto") is None  # Ray finds the running cluster itself
    for bad in ("head.lab", "10.0.0.5:", "10.0.0.5:0", "10.0.0.5:70000", "http://head:8265", ""):
        with pytest.raises(UserError, match="not a Ray cluster address"):
            ray_endpoint(bad)


def _free_port() -> int:
    """A port nothing listens on (bound, then closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Http(socketserver.StreamRequestHandler):
    def handle(self) -> None:
        self.rfile.read(24)
        self.wfile.write(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")


class _Silent(socketserver.BaseRequestHandler):
    def handle(self) -> None:
        self.request.recv(64)
        time.sleep(2.0)


@contextlib.contextmanager
def _serving(handler: type) -> Iterator[str]:
    server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def test_an_address_where_no_ray_head_answers_is_refused_naming_it() -> None:
    port = _free_port()
    with pytest.raises(UserError, match=rf"--ray 127.0.0.1:{port}: no Ray cluster answers there \(Connection refused\); .*ray start --head"):
        check_ray_address(f"127.0.0.1:{port}")
    with pytest.raises(UserError, match="no Ray cluster answers there"):
        check_ray_address("nosuchhost.invalid:6379")
    with _serving(_Http) as address, pytest.raises(UserError, match=rf"--ray {address}: something answers there, but not a Ray head"):
        check_ray_address(address)  # a web server (as at the dashboard's port)
    with _serving(_Silent) as address, pytest.raises(UserError, match=rf"--ray {address}: no Ray cluster answers there \(timed out\)"):
        check_ray_address(address, timeout=0.5)  # a server that takes the connection and never answers


def test_ray_auto_is_probed_where_ray_would_connect(monkeypatch: pytest.MonkeyPatch) -> None:
    port = _free_port()
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")  # what `auto` means first, as in ray.init
    with pytest.raises(UserError, match=rf"--ray auto \(\S+:{port}\): no Ray cluster answers there"):
        check_ray_address("auto")


def test_evolve_refuses_an_unreachable_ray_address_before_writing_anything(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    assert main(["evolve", "--robot", "twin", "--ray", f"127.0.0.1:{port}", "--pop", "4", "--gens", "1", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"hilgait evolve: error: --ray 127.0.0.1:{port}: no Ray cluster answers there") and "ray start --head" in err
    assert "\n" not in err and not (tmp_path / "s").exists()


@pytest.mark.realtime  # a local Ray and a session on it: ~15 s
def test_evolve_on_a_running_ray_cluster_by_its_address(tmp_path: Path, local_ray: str) -> None:
    """The probe lets a real head through: a session on the GCS address of the Ray this module started walks what serial walks."""
    check_ray_address(local_ray)
    flags = ["evolve", "--robot", "twin", "--pop", "4", "--gens", "1", "--seed", "4", "--periods", "2", "--warmup", "1"]
    proc = subprocess.run([sys.executable, "-m", "hilgait", *flags, "--ray", local_ray, "--out", str(tmp_path / "ray")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert main([*flags, "--workers", "1", "--out", str(tmp_path / "serial")]) == 0
    with Journal.open(tmp_path / "ray") as on_ray, Journal.open(tmp_path / "serial") as serial:
        assert on_ray.trial_results() == serial.trial_results()  # in slot order, as walked
