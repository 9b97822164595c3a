"""The in-memory bus of the lock-step runner: a publication reaches every subscriber's inbox
at its send time (zero transport latency); the receivers' delay lines add the channel delay."""

from __future__ import annotations

from dualtele.transport.inbox import Inbox


class MemoryBus:
    def __init__(self, inboxes: dict[str, Inbox]):
        self.inboxes = inboxes

    def publish(self, sender: str, payload: bytes, now_ns: int) -> None:
        for name, inbox in self.inboxes.items():
            if name != sender:
                inbox.deliver(sender, now_ns, payload)
