"""The stop and divergence policy, written once for the three runners (the lock-step runner,
its compiled fast path and batched runs, runtime/system.py; the process runner,
runtime/realtime.py):

- a run diverges at the first tick at which a node's recorded row leaves the run's limits
  (safety/divergence.py): every node steps that tick, then the run ends, with the first such
  node's words;
- a node asks the run to stop once it has had a lost peer for `safety.lost_hold` (or, with
  `safety.on_stale: stop`, a stale one): safety/state.py `stop_code`, checked after each
  tick's deliveries, node by node in the order m1, m2, slave, the first one's words kept.
"""

from __future__ import annotations

from dualtele.blocks import codes
from dualtele.jit import kernel
from dualtele.safety.state import STOP_NONE, stop_code

# why a compiled span of ticks ended (runtime/system.py)
SPAN_END = codes("span end", ("span", "grow", "events", "diverged", "stop"))


@kernel
def stop_check(g0, g1, g2, t_ns):
    """(node, stop code) of the first node (guard state gi of m1, m2, slave) that asks to stop
    at t_ns, else (-1, STOP_NONE)."""
    code = stop_code(g0, t_ns)
    if code != STOP_NONE:
        return 0, code
    code = stop_code(g1, t_ns)
    if code != STOP_NONE:
        return 1, code
    code = stop_code(g2, t_ns)
    if code != STOP_NONE:
        return 2, code
    return -1, STOP_NONE


def at(t_ns: int, what: str) -> str:
    """A run's verdict with the time it came at."""
    return f"t = {t_ns * 1e-9:.3f} s: {what}"


def divergence(t_ns: int, why: str | None, before: str | None) -> str | None:
    """The run's divergence after a node's step: the first one stays."""
    return before if before is not None or not why else at(t_ns, why)


def node_stop(guard, t_ns: int) -> str | None:
    """Why one node asks the run to stop now (the process runner's check of its own guard)."""
    return guard.stop_reason(t_ns)


def safety_stop(loops, t_ns: int) -> str | None:
    """The run's stop after a tick's deliveries: the first node (in order) that asks, in its words."""
    stop = next((f"{lp.node}: {r}" for lp in loops if (r := node_stop(lp.guard, t_ns))), None)
    return at(t_ns, stop) if stop else None


def stop_words(loop, code: int, t_ns: int) -> str:
    """The compiled check's verdict (stop_check) in the words safety_stop gives."""
    return at(t_ns, f"{loop.node}: {loop.guard.stop_message(code)}")
