"""What a backend is, and the sim backend that drives the graph's simulated robot."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

from .messages import Request, SimCommand

# (key, JSON payload): how a backend publishes without depending on a zenoh session directly.
Publish = Callable[[str, bytes], None]


@dataclass(frozen=True)
class Outcome:
    ok: bool
    detail: str


class Backend(Protocol):
    """Carries out pause/resume requests; handle() may raise, the sidecar turns that into ok=false."""

    name: str

    def handle(self, request: Request) -> Outcome: ...

    def close(self) -> None: ...


class SimBackend:
    name = "sim"

    def __init__(self, publish: Publish, sim_key: str):
        self._publish = publish
        self._sim_key = sim_key

    def handle(self, request: Request) -> Outcome:
        self._publish(self._sim_key, SimCommand(request.seq, request.action).to_json())
        return Outcome(True, f"sent {request.action.value} to the simulated robot on {self._sim_key}")

    def close(self) -> None:
        """The simulated robot keeps no state here."""
