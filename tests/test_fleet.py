"""Several rigs, one session (issue 23), through the CLI, on one local Ray cluster shared by the module.

Virtual rigs on simulated time (``dry-run --rigs N``, each its own Ray actor) walk
one session; one rig killed mid-trial loses nothing (its walk is journaled
invalid, the slot walked by another rig); a session resumes with one rig fewer;
the same seed twice gives the same journal (all but the wall-clock fields); a
served rig (``rig serve``) whose session head is killed ends torque off.
"""

from __future__ import annotations

import ipaddress
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import ray

from hilgait.cli import main
from hilgait.trials.evaluation.twin import init_ray

pytestmark = pytest.mark.realtime  # Ray, SIGKILL and SIGINT to subprocesses, a watchdog on the wall clock

SHORT = ["--pop", "4", "--periods", "1", "--warmup", "0", "--rewalk", "0", "--optimizer", "random"]  # 1-period trials: a session costs its Ray starts


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """One local Ray for the module (a start costs 5-10 s), started as hilgait starts one (``init_ray``): the CLI's
    sessions join it with --ray ADDRESS."""
    init_ray(2, None, "hilgait")
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


def hilgait(*argv: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hilgait.cli", *argv], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def finish(p: subprocess.Popen[str]) -> str:
    out, _ = p.communicate(timeout=600)
    assert p.returncode == 0, out
    return out


def rows(folder: Path) -> list[tuple[Any, ...]]:
    """Every trial and check as journaled, without the wall-clock fields (wall_time, the ticks' lateness)."""
    db = sqlite3.connect(folder / "journal.sqlite")
    out = []
    for table, cols in (("trials", "generation, slot, genome, fitness, speed, valid, reason, rig"), ("checks", "generation, kind, genome, fitness, valid, rig")):
        for r in db.execute(f"SELECT {cols}, extra FROM {table} ORDER BY id"):
            extra = json.loads(r[-1]) if r[-1] else {}
            out.append((table, *r[:-1], {k: v for k, v in extra.items() if "late" not in k and "log" not in k and "wall" not in k and "duration" not in k}))
    return out


def _descendants(root: int) -> set[int]:
    """``root`` and every process under it (by /proc/*/stat's parent pid)."""
    parent = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        parent[int(pid)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, grew = {root}, True
    while grew:
        more = {p for p, pp in parent.items() if pp in found} - found
        found |= more
        grew = bool(more)
    return found


def _listening(pids: set[int]) -> list[tuple[int, str, str]]:
    """(pid, process name, local address) of every TCP socket in LISTEN that one of ``pids`` holds (/proc/net/tcp, tcp6)."""
    addr_of: dict[str, str] = {}
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            f = line.split()
            if f[3] != "0A":  # TCP_LISTEN
                continue
            ip_hex, port_hex = f[1].split(":")
            raw = bytes.fromhex(ip_hex)
            ip = ipaddress.ip_address(b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4)))  # 32-bit words, host order
            addr_of[f[9]] = f"{ip}:{int(port_hex, 16)}"
    out = []
    for pid in pids:
        try:
            name = Path(f"/proc/{pid}/comm").read_text().strip()
            links = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
        except OSError:
            continue
        out += [(pid, name, addr_of[link[8:-1]]) for link in links if link.startswith("socket:[") and link[8:-1] in addr_of]
    return out


def _on_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address.rsplit(":", 1)[0])
    mapped = getattr(ip, "ipv4_mapped", None)  # ::ffff:127.0.0.1, an IPv6 socket bound to IPv4's loopback
    return ip.is_loopback or (mapped is not None and mapped.is_loopback)


def test_a_local_cluster_listens_on_loopback_only(cluster: str) -> None:
    """Every TCP socket the local cluster's processes (this driver, its GCS, raylet, workers, an actor) listen on is loopback;
    its actors run at normal priority (a rig's trials are real time)."""

    @ray.remote(num_cpus=0)
    class Probe:
        def pid(self) -> int:
            return os.getpid()

        def niceness(self) -> int:
            return os.getpriority(os.PRIO_PROCESS, 0)

    probe = Probe.remote()  # type: ignore[attr-defined]
    try:
        assert ray.get(probe.pid.remote()) in _descendants(os.getpid())
        assert ray.get(probe.niceness.remote()) == 0  # Ray's workers run at nice 15 unless hilgait's local cluster says 0
        listening = _listening(_descendants(os.getpid()))
        assert {"gcs_server", "raylet"} <= {name for _, name, _ in listening}, listening
        assert any(name.startswith("ray::Probe") for _, name, _ in listening), listening
        assert all(_on_loopback(address) for _, _, address in listening), listening
        assert cluster.startswith("127.0.0.1:"), cluster
    finally:
        ray.kill(probe)


def valid_slots(folder: Path) -> dict[tuple[int, int], int]:
    db = sqlite3.connect(folder / "journal.sqlite")
    return {(g, s): n for g, s, n in db.execute("SELECT generation, slot, count(*) FROM trials WHERE valid = 1 GROUP BY generation, slot")}


def test_the_same_seed_on_two_virtual_rigs_gives_the_same_journal(cluster: str, tmp_path: Path) -> None:
    """bo over two rigs, twice: the same trials, checks (elite re-walks on the next free rig) and states, and bo told each rig."""
    argv = ["dry-run", "--rigs", "2", "--gens", "2", "--seed", "3", *SHORT, "--optimizer", "bo", "--ray", cluster]
    a, b = hilgait(*argv, "--out", str(tmp_path / "a")), hilgait(*argv, "--out", str(tmp_path / "b"))
    out = finish(a)
    finish(b)
    got = rows(tmp_path / "a")
    assert got == rows(tmp_path / "b")
    assert {r[-2] for r in got if r[0] == "trials"} == {"v1", "v2"}, got  # both rigs walked, every walk attributed
    assert valid_slots(tmp_path / "a") == {(g, s): 1 for g in range(2) for s in range(4)}
    assert "makespan" in out and "simulated rig time: v1" in out, out
    with sqlite3.connect(tmp_path / "a" / "journal.sqlite") as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] == 4
        states = [json.loads(j) for (j,) in db.execute("SELECT json FROM states ORDER BY generation")]
    with sqlite3.connect(tmp_path / "b" / "journal.sqlite") as db:
        assert states == [json.loads(j) for (j,) in db.execute("SELECT json FROM states ORDER BY generation")]
    assert set(states[-1]["rigs"]) == {"v1", "v2"}  # bo's per-rig offset has its labels


def _rig_processes() -> list[int]:
    """The pids of the Ray workers of this process's cluster (the module's) that hold a virtual rig and are walking (their
    title names the call): not another test process's, whose cluster walks its own rigs at the same time."""
    found = []
    for pid in _descendants(os.getpid()) - {os.getpid()}:
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if cmd.startswith("ray::RigWorker.walk"):
            found.append(pid)
    return sorted(found)


def test_a_rig_killed_mid_trial_loses_nothing_and_its_slot_is_walked_by_another(cluster: str, tmp_path: Path) -> None:
    folder = tmp_path / "k"
    p = hilgait("dry-run", "--rigs", "2", "--gens", "2", *SHORT, "--periods", "4", "--ray", cluster, "--out", str(folder))
    victim = None
    while victim is None and p.poll() is None:
        walking = _rig_processes()
        if walking and (folder / "journal.sqlite").exists() and sqlite3.connect(folder / "journal.sqlite").execute("SELECT count(*) FROM trials").fetchone()[0]:
            victim = walking[0]
            os.kill(victim, signal.SIGKILL)
        time.sleep(0.05)
    out = finish(p)
    assert victim is not None, "no rig was walking to be killed"
    db = sqlite3.connect(folder / "journal.sqlite")
    lost = db.execute("SELECT generation, slot, rig, reason FROM trials WHERE valid = 0").fetchall()
    assert len(lost) == 1 and "stopped answering" in lost[0][3], (lost, out)
    g, slot, gone, _ = lost[0]
    again = db.execute("SELECT rig FROM trials WHERE generation = ? AND slot = ? AND valid = 1", (g, slot)).fetchall()
    assert len(again) == 1 and again[0][0] != gone  # walked by another rig
    assert valid_slots(folder) == {(g, s): 1 for g in range(2) for s in range(4)}  # nothing lost, nothing twice
    later = db.execute("SELECT rig FROM trials WHERE id > (SELECT id FROM trials WHERE valid = 0)").fetchall()
    assert gone not in {r[0] for r in later}


def test_a_session_resumes_with_one_rig_fewer(cluster: str, tmp_path: Path) -> None:
    folder = tmp_path / "r"
    p = hilgait("dry-run", "--rigs", "2", "--gens", "3", *SHORT, "--ray", cluster, "--out", str(folder))  # 3: SIGINT lands before the end
    while p.poll() is None:
        if (folder / "journal.sqlite").exists() and sqlite3.connect(folder / "journal.sqlite").execute("SELECT count(*) FROM generations").fetchone()[0]:
            p.send_signal(signal.SIGINT)
            break
        time.sleep(0.05)
    p.communicate(timeout=120)
    before = valid_slots(folder)
    assert before and len(before) < 12  # cut before its end
    out = finish(hilgait("evolve", "--resume", str(folder), "--rigs", "v2", "--ray", cluster, "--no-live"))
    db = sqlite3.connect(folder / "journal.sqlite")
    assert valid_slots(folder) == {(g, s): 1 for g in range(3) for s in range(4)}, out
    n_before = sum(before.values())
    after = [r[0] for r in db.execute("SELECT rig FROM trials ORDER BY id").fetchall()][n_before:]
    assert after and set(after) == {"v2"}, after  # v1 is gone: its share went to v2


def test_a_flat_rig_of_two_costs_only_its_own_walk(cluster: str, tmp_path: Path) -> None:
    """v2's battery is flat (--rig-faults v2:voltage=10.2, below the 10.5 V start window): its walk is journaled invalid,
    cause voltage, the slot walked by v1; v2 stays out (it is still flat), every slot ends valid, torque off on both."""
    folder = tmp_path / "f"
    out = finish(hilgait("dry-run", "--rigs", "2", "--gens", "1", *SHORT, "--rig-faults", "v2:voltage=10.2", "--ray", cluster, "--out", str(folder)))
    db = sqlite3.connect(folder / "journal.sqlite")
    lost = db.execute("SELECT generation, slot, rig, reason FROM trials WHERE valid = 0").fetchall()
    assert len(lost) == 1 and lost[0][2] == "v2" and lost[0][3].startswith("voltage: rig v2: refusing to start: supply reads 10.2"), (lost, out)
    g, slot = lost[0][:2]
    assert db.execute("SELECT rig FROM trials WHERE generation = ? AND slot = ? AND valid = 1", (g, slot)).fetchall() == [("v1",)]
    assert valid_slots(folder) == {(g, s): 1 for g in range(1) for s in range(4)}
    assert {r for (r,) in db.execute("SELECT rig FROM trials WHERE valid = 1")} == {"v1"}
    assert "rig v1: torque off" in out and "rig v2: torque off" in out, out


def test_a_rig_worker_at_rays_nice_15_goes_back_to_0_or_says_how() -> None:
    """A served rig joins a cluster ``ray start`` made, whose workers run at nice 15: the worker lowers itself where the OS
    lets it (root, CAP_SYS_NICE, RLIMIT_NICE), else it says (a line of the served rig's) how to start the node."""
    code = "import os; os.nice(15); from hilgait.trials.app.rigworker import at_normal_priority as f; n = f(); print(os.getpriority(os.PRIO_PROCESS, 0), n)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True).stdout.split(maxsplit=1)
    assert (out[0], out[1].strip()) == ("0", "None") or (out[0] == "15" and "RAY_worker_niceness=0 ray start" in out[1]), out


def test_bad_fleet_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Each refused before a folder or a Ray is made; in process (each a subprocess cost ~0.8 s of CPU), but the rig that
    cannot open, which starts hilgait's own local Ray."""
    a = tmp_path / "a.toml"
    a.write_text('[rig]\nport = "/dev/null"\nmorphology = "active"\n')
    b = tmp_path / "b.toml"
    b.write_text('[rig]\nport = "/dev/zero"\nmorphology = "static"\n')
    for argv, want in (
        (["evolve", "--rigs", f"{a},{a}"], "is given twice"),
        (["evolve", "--rigs", f"{a},{b}"], "different robots"),
        (["dry-run", "--rigs", "2", "--ray", "127.0.0.1:1"], "no Ray cluster answers"),
        (["dry-run", "--rigs", "2", "--rig-faults", "v3:voltage=9"], "no rig named 'v3'"),
        (["dry-run", "--rig-faults", "v1:voltage=9"], "--rig-faults is for several virtual rigs"),
        (["dry-run", "--rigs", "2", "--rig-faults", "v1:volts=9"], "cannot read 'volts=9'"),
        (["evolve", "--rigs", f"{a},{tmp_path / 'c.toml'}"], "c.toml"),  # a missing file
    ):
        code = main([*argv, "--out", str(tmp_path / "x")])
        err = capsys.readouterr().err
        assert code == 2 and want in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "x").exists()
    gone = tmp_path / "gone.toml"  # a rig that cannot open (its port is not there): refused before the folder is written
    gone.write_text('[rig]\nport = "/dev/hilgait-no-such-port"\nencoder_port = "/dev/hilgait-no-such-encoder"\n')
    other = tmp_path / "other.toml"
    other.write_text('[rig]\nport = "/dev/hilgait-no-such-port-2"\nencoder_port = "/dev/hilgait-no-such-encoder-2"\n')
    argv = ["evolve", "--rigs", f"{gone},{other}", "--out", str(tmp_path / "y")]  # hilgait's own local Ray (the suite's one test of that start)
    out = subprocess.run([sys.executable, "-m", "hilgait.cli", *argv],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "rig gone did not open" in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert not (tmp_path / "y").exists()


def test_a_served_rig_ends_torque_off_when_its_session_head_is_killed(cluster: str, tmp_path: Path) -> None:
    server = hilgait("rig", "serve", "--dry-run", "--name", "w1", "--ray", cluster)
    try:
        actor = None
        while actor is None:
            assert server.poll() is None, server.communicate()[0]
            try:
                actor = ray.get_actor("rig:w1", namespace="hilgait")
            except ValueError:
                time.sleep(0.2)
        folder = tmp_path / "h"
        head = hilgait("evolve", "--robot", "dynamixel", "--ray", cluster, "--pop", "2", "--gens", "50", "--periods", "2", "--warmup", "0",
                       "--optimizer", "random", "--out", str(folder), "--no-live")
        while not ((folder / "journal.sqlite").exists() and sqlite3.connect(folder / "journal.sqlite").execute("SELECT count(*) FROM trials").fetchone()[0]):
            assert head.poll() is None, head.communicate()[0]
            time.sleep(0.1)
        head.kill()  # the head gone without a word: no close, no release
        head.communicate()
        killed = time.monotonic()
        give_up = killed + 60.0  # a guard against hanging, not a margin: the watchdog acts after 3 s
        while any(ray.get(actor.torque.remote())) and time.monotonic() < give_up:
            time.sleep(0.1)
        print(f"torque off {time.monotonic() - killed:.1f} s after the head was killed")
        assert not any(ray.get(actor.torque.remote())), "the served rig kept torque on 60 s after its head was killed"
    finally:
        server.send_signal(signal.SIGINT)
        try:
            out, _ = server.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            server.kill()  # not left serving: the failure is the test's
            raise
    assert "watchdog: no word from the session's head" in out and "Traceback" not in out, out
