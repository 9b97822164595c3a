"""Safe behaviour under faults, as pure cores (no clock, no socket): the runtime passes times
and link facts in, the node cores apply the result.

- `watchdog.Watchdog`: per peer "ok" / "stale" / "lost" from arrival gaps and liveliness.
- `ramp.Engagement`: the factor g in [0, 1] that fades between the teleoperation law (1) and
  the safe behaviour (0); every run starts at 0 and ramps in.
- `laws`: the safe behaviours (master: reflected force scaled by g plus damping; slave: hold
  the position where it went safe, with damping).
- `guard.SafetyGuard`: the three together, with the event log and the stop decision.

See docs/faults.md.
"""

from dualtele.safety.guard import SafetyGuard  # noqa: F401
