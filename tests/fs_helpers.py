"""Whether a private tmpfs can be mounted here: the real full disks of the fault tests need it
(root, or a user namespace)."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path


def mount_refused(tmp: Path, size: str = "4k") -> str | None:
    """None if a private tmpfs of ``size`` can be mounted under ``tmp``, else why not."""
    if shutil.which("unshare") is None:
        return "no unshare(1)"
    probe = tmp / "probe"
    probe.mkdir()
    done = subprocess.run(
        [
            "unshare",
            "-m",
            "sh",
            "-c",
            f"mount -t tmpfs -o size={size} tmpfs {shlex.quote(str(probe))}",
        ],
        capture_output=True,
        text=True,
    )
    return None if done.returncode == 0 else f"cannot mount a tmpfs: {done.stderr.strip()}"
