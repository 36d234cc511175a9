"""pypot's own venv, ``.venv-pypot/`` (git-ignored), for tests/test_pypot_client.py.

Built with ``pip install --no-deps`` (pypot's requirements pull opencv-contrib-python, whose ``cv2`` clashes with
opencv-python-headless), pypot's Dynamixel IO pinned to this venv's pyserial and numpy, and built again when those
pins change. ``make test`` builds it before the timed run (``python tests/pypot_venv.py``); the test's fixture builds it
on first use when pytest runs alone.
"""

from __future__ import annotations

import fcntl
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYPOT_VENV = ROOT / ".venv-pypot"


def requirements() -> list[str]:
    return ["pypot==5.0.2", f"pyserial=={version('pyserial')}", f"numpy=={version('numpy')}"]


def build() -> Path:
    """The python of ``.venv-pypot``, built if missing or pinned otherwise; one builder at a time (a lock file)."""
    python, stamp = PYPOT_VENV / "bin" / "python", PYPOT_VENV / "hilgait-requirements.txt"
    wanted = "\n".join(requirements())
    with open(ROOT / ".venv-pypot.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (python.exists() and stamp.exists() and stamp.read_text() == wanted):
            for cmd in ([sys.executable, "-m", "venv", "--clear", str(PYPOT_VENV)],
                        [str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "--no-deps", *requirements()]):
                done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
                if done.returncode != 0:
                    raise RuntimeError(f"building {PYPOT_VENV} failed: {' '.join(cmd)}\n{done.stdout}\n{done.stderr}")
            stamp.write_text(wanted)
    return python


if __name__ == "__main__":
    print(f"pypot's venv: {build()}")
