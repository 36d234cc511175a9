"""Batch evaluation of genomes on the twin: serial, a local process pool, or Ray.

Each is an ``Evaluator`` (``hilgait.trial.outcome``): ``evaluate(genomes)``
yields one ``Outcome`` per genome, in index order, as each finishes (so the
session journals trial by trial).

Every backend runs the same deterministic ``TwinEvaluator`` (one per worker
process, per morphology, trial settings and physics), and results are ordered
by index, so a seed gives the same results on any backend and worker count.
The physics (``TwinPhysics``: the session's twin, or a reality file) travels to
the workers as data with each task. Trials are numbered in the order the
genomes are given, from ``first_trial`` (a session passes its journal's next
attempt number, so a resumed session numbers its trials as the uninterrupted
one did): a physics with per-trial variation or reading noise draws from that
number, on whichever worker walks it. An ensemble physics walks each genome
on its K members in the worker that took it (``TwinEvaluator.walk``); the
members' fitnesses and speeds go in the outcome's ``extra`` (the journal row's
JSON), the statistic is the fitness.

Both parallel backends are pull-based: a worker takes the next genome when it is
free (the pool's ``imap`` with ``chunksize=1``; Ray keeps one task in flight per
actor, through ``dispatch.pull``, the scheduler a fleet of rigs uses too), so one
slow worker does not hold the batch. A ``--ray ADDRESS`` is
probed before ``ray.init`` (which retries an unreachable head for minutes) and
refused in seconds, naming the address and how to start a cluster.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import multiprocessing
import os
import re
import signal
import socket
import threading
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.sim_twin.evaluate import TwinEvaluator
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trial.outcome import Evaluator, Outcome
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import TrialResult
from hilgait.trials.evaluation.dispatch import pull

_WORKER_EVALUATORS: dict[tuple[str, TrialConfig, str], TwinEvaluator] = {}  # per worker process: (morphology, config, physics) -> TwinEvaluator


def physics_key(physics: TwinPhysics) -> str:
    """A hashable, exact identity of a physics (its canonical JSON)."""
    return json.dumps(physics.to_dict(), sort_keys=True)


def evaluate_one(
    morphology_name: str, config: TrialConfig, genome: np.ndarray, physics: TwinPhysics = TwinPhysics(), trial: int | None = None,
) -> tuple[TrialResult, dict[str, Any]]:
    """Run one twin trial (number ``trial``) in this process, reusing this process's ``TwinEvaluator`` for that physics;
    the result and its journal extra (an ensemble's members)."""
    key = (morphology_name, config, physics_key(physics))
    if key not in _WORKER_EVALUATORS:
        _WORKER_EVALUATORS[key] = TwinEvaluator(morphology_name, config, physics=physics)
    return _WORKER_EVALUATORS[key].walk(genome, trial)


def _evaluate_task(task: tuple[str, TrialConfig, np.ndarray, TwinPhysics, int]) -> tuple[TrialResult, dict[str, Any]]:
    return evaluate_one(*task)


def _outcome(walked: tuple[TrialResult, dict[str, Any]]) -> Outcome:
    result, extra = walked
    return Outcome(result, extra=extra) if extra else Outcome(result)


def _ignore_sigint() -> None:
    """Pool worker start-up: Ctrl-C (which the terminal sends to every process of the group) is the parent's to handle,
    so a worker neither prints a traceback nor dies before the parent terminates the pool."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class SerialEvaluator:
    """All trials in this process, one after another."""

    def __init__(self, morphology_name: str, config: TrialConfig = TrialConfig(), physics: TwinPhysics = TwinPhysics(), first_trial: int = 1) -> None:
        self._twin = TwinEvaluator(morphology_name, config, physics=physics)
        self.next_trial = first_trial

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for g in genomes:
            trial, self.next_trial = self.next_trial, self.next_trial + 1
            yield _outcome(self._twin.walk(np.asarray(g, dtype=float), trial))

    def close(self) -> None:
        self._twin.close()


class PoolEvaluator:
    """A local process pool (spawned, so no forked bullet or thread state); each worker holds its own twin."""

    def __init__(
        self, morphology_name: str, config: TrialConfig = TrialConfig(), workers: int | None = None, physics: TwinPhysics = TwinPhysics(), first_trial: int = 1,
    ) -> None:
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise UserError(f"--workers must be >= 1, got {self.workers}")
        self.morphology_name, self.config, self.physics, self.next_trial = morphology_name, config, physics, first_trial
        # Workers are born ignoring Ctrl-C (a spawned interpreter keeps an ignored SIGINT): one that arrives while a worker
        # still imports, before its initializer runs, would otherwise print that worker's traceback.
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            self._pool = multiprocessing.get_context("spawn").Pool(self.workers, initializer=_ignore_sigint)
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        first, self.next_trial = self.next_trial, self.next_trial + len(genomes)
        tasks = [(self.morphology_name, self.config, np.asarray(g, dtype=float), self.physics, first + k) for k, g in enumerate(genomes)]
        for walked in self._pool.imap(_evaluate_task, tasks, chunksize=1):
            yield _outcome(walked)

    def close(self) -> None:
        self._pool.terminate()
        self._pool.join()


RAY_PROBE_S = 5.0  # seconds for a head to accept a TCP connection and to answer gRPC's greeting: a live GCS takes milliseconds
_H2_GREETING = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes(3) + b"\x04" + bytes(5)  # HTTP/2 preface + empty SETTINGS (RFC 9113 3.4)
_START_A_CLUSTER = "start one on the head node with `ray start --head` and pass the address it prints (HOST:6379), or give --ray no address for a local Ray"


def ray_endpoint(address: str) -> tuple[str, int] | None:
    """The host and port of a Ray address ``HOST:PORT``, ``[IPV6]:PORT`` or ``ray://HOST:PORT``; None for ``auto``
    (Ray finds the running cluster itself). A malformed address is a ``UserError``."""
    if address == "auto":
        return None
    m = re.fullmatch(r"(?:ray://)?(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]|(?P<host>[^\s:/\[\]]+)):(?P<port>\d{1,5})", address)
    if m is None or not 0 < int(m["port"]) < 65536:
        raise UserError(f"--ray {address}: not a Ray cluster address", "give the head's HOST:PORT as `ray start --head` prints it (HOST:6379)")
    return m["v6"] or m["host"], int(m["port"])


def check_ray_address(address: str, timeout: float = RAY_PROBE_S) -> None:
    """Refuse, within about ``2 * timeout`` seconds, a ``--ray`` address where no Ray head answers.

    ``ray.init`` retries an unreachable head for minutes, printing warnings that name the node's own IP
    rather than the address given, and holds off SIGTERM meanwhile; a TCP connect and the HTTP/2
    greeting every gRPC server (a Ray GCS, a Ray Client server) answers with a SETTINGS frame tell a
    missing head, and a port that is something else (the dashboard's 8265), apart in milliseconds.
    With ``RAY_USE_TLS`` the greeting is not sent (a TLS server would not answer it). ``auto`` is probed
    at the address Ray would use (``RAY_ADDRESS``, else the cluster ``ray start`` last started here).
    """
    endpoint = ray_endpoint(address)
    if endpoint is None:
        found = _auto_address()
        if found is None:
            return
        address, endpoint = f"auto ({found})", ray_endpoint(found)
    assert endpoint is not None
    try:
        with socket.create_connection(endpoint, timeout=timeout) as conn:
            if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
                return
            conn.sendall(_H2_GREETING)
            reply = b""
            while len(reply) < 9 and (chunk := conn.recv(9 - len(reply))):
                reply += chunk
    except OSError as exc:  # refused, unreachable, timed out, an unknown host
        reason = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise UserError(f"--ray {address}: no Ray cluster answers there ({reason})", _START_A_CLUSTER) from None
    if len(reply) < 9 or reply[3] != 0x04:  # a frame header: 3 bytes length, 1 byte type (4 = SETTINGS)
        raise UserError(
            f"--ray {address}: something answers there, but not a Ray head (it does not speak gRPC)",
            "give the head's GCS address as `ray start --head` prints it (HOST:6379 by default), not the dashboard's (HOST:8265)",
        )


def _auto_address() -> str | None:
    """The cluster ``--ray auto`` means, by Ray's own lookup (None if this Ray has no such function: not probed)."""
    try:
        from ray._private.services import canonicalize_bootstrap_address  # no public equivalent
    except ImportError:
        return None
    try:
        return canonicalize_bootstrap_address("auto")
    except ConnectionError:
        raise UserError("--ray auto: no running Ray cluster found on this machine", _START_A_CLUSTER) from None


class _RayWorker:
    """A Ray actor holding its own twin."""

    def __init__(self, morphology_name: str, config: TrialConfig, physics: TwinPhysics) -> None:
        self.morphology_name, self.config, self.physics = morphology_name, config, physics

    def evaluate(self, genome: np.ndarray, trial: int) -> tuple[TrialResult, dict[str, Any]]:
        return evaluate_one(self.morphology_name, self.config, genome, self.physics, trial)


class RayEvaluator:
    """Ray actors, one per worker: a local Ray (localhost, no dashboard) when ``address`` is None.

    An ``address`` is checked first (``check_ray_address``), so a head that is not there is refused in
    seconds. ``ray.init`` installs its own SIGTERM handler (``sys.exit``); the caller's is put back, so a
    command that turns SIGTERM into its interrupt path keeps it.
    """

    worker: type = _RayWorker  # the actor class (a test swaps in a slow one)

    def __init__(
        self, morphology_name: str, config: TrialConfig = TrialConfig(), workers: int | None = None, address: str | None = None,
        physics: TwinPhysics = TwinPhysics(), first_trial: int = 1,
    ) -> None:
        if address is not None:
            check_ray_address(address)
        import ray

        self._started = not ray.is_initialized()
        if self._started:
            init_ray(workers, address)
        self.workers = workers or max(int(ray.cluster_resources().get("CPU", 1)), 1)
        actor: Any = ray.remote(num_cpus=1)(self.worker)  # an actor class (ray's stubs do not type the decorator's result)
        self._actors: list[Any] = [actor.remote(morphology_name, config, physics) for _ in range(self.workers)]
        self.next_trial = first_trial

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        """Pull-based: one task in flight per actor, the next genome to whichever actor finishes first; outcomes
        are yielded in index order, and slot ``k`` is trial ``first + k`` whichever actor walks it."""
        import ray

        first, self.next_trial = self.next_trial, self.next_trial + len(genomes)
        actors = self._actors

        def submit(worker: int, slot: int) -> Any:
            return actors[worker].evaluate.remote(np.asarray(genomes[slot], dtype=float), first + slot)

        def collect(worker: int, slot: int, ref: Any) -> tuple[tuple[TrialResult, dict[str, Any]], bool]:
            return ray.get(ref), True

        for _, walked in pull(len(genomes), list(range(len(actors))), submit, collect):
            yield _outcome(walked)

    def close(self) -> None:
        import ray

        for a in self._actors:
            ray.kill(a)
        self._actors = []
        if self._started:
            ray.shutdown()


def init_ray(workers: int | None, address: str | None, namespace: str | None = None, resources: dict[str, float] | None = None) -> None:
    """``ray.init`` for a local Ray of ``workers`` CPUs (``address`` None; with custom ``resources``: a fleet's rigs) or a
    cluster, in ``namespace``, with the caller's SIGTERM handler kept: Ray's (``sys.exit``) acts only during the call, and a
    SIGTERM it caught there goes on to the caller's handler."""
    import ray

    main = threading.current_thread() is threading.main_thread()
    term = signal.getsignal(signal.SIGTERM) if main else None
    try:
        quiet: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False, "namespace": namespace}
        if address is None:
            with _loopback_only():
                ray.init(
                    address="local", num_cpus=workers or os.cpu_count() or 1, _node_ip_address="127.0.0.1", resources=resources,
                    _system_config={"worker_niceness": 0}, **quiet,
                )  # new, not a `ray start` one; its workers at nice 0, not Ray's 15: a rig actor's trials run in real time
        else:
            try:
                with _loopback_only() if _on_loopback(address) else contextlib.nullcontext():
                    ray.init(address=address, **quiet)
            except ConnectionError as exc:  # no head there after all, or a token the head does not take (its message says how)
                auth = type(exc).__name__ == "AuthenticationError"
                raise UserError(f"--ray {address}: {str(exc).splitlines()[0]}", "" if auth else _START_A_CLUSTER) from None
    except SystemExit as exc:
        ray.shutdown()
        if exc.code == signal.SIGTERM and callable(term):
            term(signal.SIGTERM, None)
        raise
    finally:
        if term is not None:
            signal.signal(signal.SIGTERM, term)


def _on_loopback(address: str) -> bool:
    """A Ray address on this computer's loopback (a cluster hilgait started, or `ray start --node-ip-address 127.0.0.1`):
    a driver joining it must take 127.0.0.1 as its own node address too, or it waits for a raylet on the host's address."""
    endpoint = ray_endpoint(address)
    if endpoint is None:
        try:
            endpoint = ray_endpoint(_auto_address() or "")
        except UserError:
            return False
    if endpoint is None:
        return False
    try:
        return endpoint[0] == "localhost" or ipaddress.ip_address(endpoint[0]).is_loopback
    except ValueError:  # a host name
        return False


@contextlib.contextmanager
def _loopback_only() -> Iterator[None]:
    """A local Ray started inside listens on loopback only (GCS, raylet, workers, their gRPC servers).

    Ray 2.61 turns a node address of 127.0.0.1 into the host's network address (``resolve_ip_for_localhost``)
    unless its ``ENABLE_RAY_CLUSTER`` is off (as on macOS/Windows), and every process binds the node address: off
    for the ``ray.init`` call alone (the node address is then fixed for the cluster's life), on again after it.
    """
    from ray._private import ray_constants  # no public switch: RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 is read at import

    before = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = before


def make_evaluator(
    morphology_name: str, config: TrialConfig = TrialConfig(), workers: int | None = None, ray: str | bool | None = None,
    physics: TwinPhysics = TwinPhysics(), first_trial: int = 1,
) -> Evaluator:
    """The backend for ``--workers N`` / ``--ray [ADDRESS]``: Ray if ``ray`` is set ("local" or True = start
    one here), else a process pool, or serial for one worker; every trial walks on ``physics`` (the default
    twin, a ``--twin`` file, or a ``--reality`` file for the fast "rig" path), numbered from ``first_trial``."""
    if ray:
        return RayEvaluator(morphology_name, config, workers, None if ray in (True, "local") else str(ray), physics, first_trial)
    if workers is not None and workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if (workers or os.cpu_count() or 1) == 1:
        return SerialEvaluator(morphology_name, config, physics, first_trial)
    return PoolEvaluator(morphology_name, config, workers, physics, first_trial)
