"""``hilgait virtual-bus``: the stand-in robot for a rehearsal (servos and hub encoder on ptys), until Ctrl-C or SIGTERM."""

from __future__ import annotations

import signal
from pathlib import Path

from hilgait.sim_twin.faults import parse_faults
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.rehearsal import serve
from hilgait.trials.app.physics_files import read_reality


def virtual_bus(morphology: str, faults_text: str, wire_time: bool, usb_latency_ms: float, link: Path | None, reality: Path | None) -> int:
    """Serve the virtual rig (``reality``'s physics, else the twin's) with ``faults``; ``link``: stable links and a calibration there."""
    faults = parse_faults(",".join(filter(None, (faults_text, f"usb_latency_ms={usb_latency_ms:g}"))))
    physics = read_reality(reality, "--reality") if reality is not None else TwinPhysics()

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)  # stop cleanly on SIGTERM too: the links are removed
    serve(morphology, faults, wire_time, link, say=lambda line: print(line, flush=True), physics=physics)
    return 0
