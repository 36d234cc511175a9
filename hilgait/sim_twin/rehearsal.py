"""The virtual rig as a stand-in robot for rehearsing the real session path (``hilgait virtual-bus --link DIR``).

Starts the rig process with its servo bus and a twin-driven hub encoder (each
on its own pty) and, with ``link``, makes ``DIR/servos`` and ``DIR/encoder``
symlinks to the ptys (the pty numbers change every run; the links do not) and
writes ``DIR/calibration.toml`` with the virtual encoder's counts per lap and
the path radius. ``examples/virtual-rig.toml`` names exactly those paths, so
``hilgait evolve --config examples/virtual-rig.toml`` runs what the robot will.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hilgait.atomic import write_atomic
from hilgait.calibration.file import Calibration, HubCal, save_calibration
from hilgait.errors import UserError
from hilgait.morphology import morphology
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.pty_rig import AttachmentSpec, RigHandle, start_rig

ENCODER_COUNTS_PER_LAP = 2400.0  # the virtual encoder's (a 600-line quadrature encoder)
LINKS = ("servos", "encoder")
RIG_FILE = "virtual-rig.json"  # in the link folder: which robot the stand-in is (``linked_morphology``)


def encoder_spec(counts_per_lap: float = ENCODER_COUNTS_PER_LAP, dropouts: tuple[tuple[float, float], ...] = (), seed: int = 0) -> AttachmentSpec:
    """The twin-driven hub encoder on its own pty; ``dropouts`` as ``Faults.encoder_dropouts`` (at s, for s, from the rig's start)."""
    return AttachmentSpec("hilgait.sim_twin.virtual_encoder:VirtualEncoder", encoder_kwargs(counts_per_lap, dropouts, seed))


def encoder_kwargs(counts_per_lap: float, dropouts: tuple[tuple[float, float], ...], seed: int) -> dict:
    """The rig's virtual encoder: 0.3 counts of noise, ``dropouts`` (at s, for s) as its silent windows (start, end)."""
    return {"counts_per_lap": counts_per_lap, "noise_counts": 0.3, "dropouts": tuple((at, at + d) for at, d in dropouts), "seed": seed}


def linked_morphology(port: str) -> str | None:
    """The morphology of the virtual rig whose link ``port`` is (its folder's ``virtual-rig.json``), None for any other port."""
    path = Path(port)
    if not path.is_symlink():
        return None
    try:
        value = json.loads((path.parent / RIG_FILE).read_text()).get("morphology")
    except (OSError, ValueError, AttributeError):
        return None
    return value if isinstance(value, str) else None


def make_links(rig: RigHandle, folder: Path) -> None:
    """``folder/servos`` and ``folder/encoder`` pointing at the rig's ptys, the matching ``folder/calibration.toml`` and
    ``folder/virtual-rig.json`` (the stand-in's morphology)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--link {folder}: cannot make the folder ({exc.strerror})", "give a folder you may write to") from None
    for name, target in zip(LINKS, (rig.port, rig.attachments[0]["port"])):
        link = folder / name
        if link.is_symlink() or link.exists():
            if not link.is_symlink():
                raise UserError(f"--link {folder}: {link} exists and is not a link", "choose another folder")
            link.unlink()  # a link of an earlier run: its pty is gone
        os.symlink(target, link)
    radius = morphology(rig.morphology.name).hub_radius
    write_atomic(folder / RIG_FILE, json.dumps({"morphology": rig.morphology.name}) + "\n", backup=False)  # a session on another robot is refused
    save_calibration(Calibration(hub=HubCal(path_radius=radius, counts_per_lap=ENCODER_COUNTS_PER_LAP)), folder / "calibration.toml", backup=False)


def serve(morphology_name: str, faults: Faults, wire_time: bool, link: Path | None, say: Callable[[str], None] = print, **rig: Any) -> None:
    """Run the virtual rig until Ctrl-C (or SIGTERM raised as KeyboardInterrupt), printing its ports first."""
    with start_rig(morphology_name, faults=faults, wire_time=wire_time, attachments=[encoder_spec(seed=faults.seed)], **rig) as handle:
        say(handle.port)
        n = len(handle.truth().goal_ticks)
        say(f"virtual rig: {morphology_name}, {n} AX-18As on {handle.port}, hub encoder on {handle.attachments[0]['port']}")
        if link is not None:
            make_links(handle, link)
            say(f"links: {link / 'servos'}, {link / 'encoder'}; calibration: {link / 'calibration.toml'}")
            say("rehearse the session:  hilgait evolve --config examples/virtual-rig.toml   (Ctrl-C here stops the rig)")
        else:
            say(f"try `hilgait scan --port {handle.port} --ids 1-6`; Ctrl-C to stop")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            if link is not None:
                for name in LINKS:
                    (link / name).unlink(missing_ok=True)
