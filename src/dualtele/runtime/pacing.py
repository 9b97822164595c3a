"""Pacing a loop on absolute deadlines of the monotonic clock (the process runner's clock),
and resynchronising it to that clock after a stall."""

from __future__ import annotations

import ctypes
import time

SPIN_NS = 50_000           # sleep to 50 us before a deadline (1 us timer slack), then spin


def lower_timer_slack() -> None:
    """Ask for 1 us timer slack (default 50 us) so that sleeps end closer to their target."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0)   # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass


def wait_until(deadline_ns: int, spin_ns: int = SPIN_NS) -> None:
    """Sleep to `spin_ns` before the deadline, then spin to it. The spin gives up the
    interpreter lock at every turn (`sleep(0)`), so that a Zenoh callback thread delivering a
    peer's message is not held back by the waiting loop."""
    mono = time.monotonic_ns
    sleep = time.sleep
    while True:
        rem = deadline_ns - mono()
        if rem <= 0:
            return
        if rem > spin_ns:
            sleep((rem - spin_ns) * 1e-9)
        else:
            while mono() < deadline_ns:
                sleep(0)
            return


def resync(k: int, now_ns: int, epoch_ns: int, Ts_ns: int, after_ns: int, last: int | None = None) -> int:
    """The tick to run at `now_ns` when tick k is next: k itself while it is at most `after_ns`
    late (a late tick runs at once: a short delay is caught up), else — after a stall (the host
    did not run the process: SIGSTOP, a suspended VM, swapping) — the tick due now, at most
    `last`: the ticks between are skipped, never replayed back to back, so the device never
    gets a burst of commands and the time series shows the gap."""
    if now_ns - (epoch_ns + k * Ts_ns) <= after_ns:
        return k
    due = (now_ns - epoch_ns) // Ts_ns
    if last is not None:
        due = min(due, last)
    return max(k, int(due))
