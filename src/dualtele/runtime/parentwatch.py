"""Notice at once when the launcher that started this node dies.

The launcher puts its pid in the environment (`DUALTELE_LAUNCHER_PID`); the node opens a pidfd
of it (Linux 5.3+) and a thread of its own blocks in poll() on it, which returns the moment
the launcher exits, however it died (SIGKILL included) and whatever wrapper sits between the
two (`ip netns exec`, sudo). Without pidfds the thread checks every 20 ms whether the launcher
still exists and is still this process's parent. A parent-death signal (prctl
PR_SET_PDEATHSIG) is not used: it fires when the launcher's *thread* that started the node
ends, not its process.
"""

from __future__ import annotations

import os
import select
import threading
from typing import Callable

ENV = "DUALTELE_LAUNCHER_PID"
POLL_S = 0.02


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class ParentWatch:
    def __init__(self, pid: int, on_death: Callable[[str], None]):
        self.pid, self.on_death = pid, on_death
        self.dead = False
        self._wake_r, self._wake_w = os.pipe()
        self._closed = False
        self._ppid0 = os.getppid()
        try:
            self._fd = os.pidfd_open(pid)
        except ProcessLookupError:
            self._fd = None
            self._report()
            return
        except (OSError, AttributeError):
            self._fd = -1                          # no pidfds: poll
        self._t = threading.Thread(target=self._run, name="launcher-watch", daemon=True)
        self._t.start()

    @classmethod
    def from_env(cls, on_death: Callable[[str], None]) -> "ParentWatch | None":
        v = os.environ.get(ENV)
        if not v or not v.isdigit():
            return None
        return cls(int(v), on_death)

    def _report(self) -> None:
        if not self.dead and not self._closed:
            self.dead = True
            self.on_death(f"the launcher (pid {self.pid}) died")

    def _run(self) -> None:
        p = select.poll()
        p.register(self._wake_r, select.POLLIN)
        if self._fd >= 0:
            p.register(self._fd, select.POLLIN)
            ready = p.poll()
            if any(fd == self._fd for fd, _ in ready):
                self._report()
            return
        direct = self._ppid0 == self.pid
        while not p.poll(POLL_S * 1000):
            if not _alive(self.pid) or (direct and os.getppid() != self.pid):
                self._report()
                return

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass
        t = getattr(self, "_t", None)
        if t is not None:
            t.join(1.0)
        for fd in (self._wake_r, self._wake_w, self._fd):
            if fd is not None and fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
