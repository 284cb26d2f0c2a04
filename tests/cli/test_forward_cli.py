"""``--forward`` on the command line: refused with the reason where it cannot work (exit 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


def _gs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)


def test_forward_with_px4_is_exit_2_with_the_reason():
    r = _gs("fly", "--autopilot", "px4", "--vehicle", "udpin://127.0.0.1:0", "--video", "0",
            "--no-web", "--forward", "udpout:127.0.0.1:14551")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "not available with the PX4 driver" in r.stderr and "link.forward" in r.stderr


def test_a_bad_forward_url_is_exit_2_naming_it():
    r = _gs("sim", "--scenario", "flat", "--lockstep", "--forward", "udpout:127.0.0.1:99999")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "link.forward" in r.stderr and "port 99999 out of range" in r.stderr
