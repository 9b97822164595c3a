"""A tiny tmpfs for the full-disk tests: mounted for one test, always unmounted after it."""

from __future__ import annotations

import os
import shutil
import subprocess
from contextlib import contextmanager
from pathlib import Path

import pytest


def tmpfs_unavailable() -> str | None:
    if os.geteuid() != 0:
        return "mounting a tmpfs needs root"
    if shutil.which("mount") is None or shutil.which("umount") is None:
        return "no mount/umount commands"
    return None


@contextmanager
def tiny_tmpfs(where: Path, size_kb: int):
    """Mount a tmpfs of `size_kb` KiB at `where` (made if needed); skip the test if that is
    impossible here (no root, no CAP_SYS_ADMIN in a container); unmount at the end, lazily if
    something still holds it."""
    why = tmpfs_unavailable()
    if why:
        pytest.skip(why)
    where.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k,mode=0755", "tmpfs", str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield where
    finally:
        if subprocess.run(["umount", str(where)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(where)], capture_output=True)

