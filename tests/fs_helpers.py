"""A tiny tmpfs for the full-disk tests: mounted for one test, always unmounted after it."""

from __future__ import annotations

import os
import shutil
import subprocess
from contextlib import contextmanager
from pathlib import Path

from conftest import AS_ROOT, require


@contextmanager
def tiny_tmpfs(where: Path, size_kb: int):
    """Mount a tmpfs of `size_kb` KiB at `where` (made if needed); unmount at the end, lazily
    if something still holds it. Without root or the mount commands (which .ci/run provides):
    skipped by hand, failed in CI; where the mount itself is refused (no CAP_SYS_ADMIN in a
    container): skipped, with mount's reason."""
    require(os.geteuid() == 0, "mounting a tmpfs needs root", AS_ROOT)
    require(shutil.which("mount") is not None and shutil.which("umount") is not None,
            "no mount/umount commands", "apt-get install mount")
    where.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k,mode=0755", "tmpfs", str(where)],
                       capture_output=True, text=True)
    require(r.returncode == 0, f"cannot mount a tmpfs here: {r.stderr.strip()}", None)
    try:
        yield where
    finally:
        if subprocess.run(["umount", str(where)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(where)], capture_output=True)
