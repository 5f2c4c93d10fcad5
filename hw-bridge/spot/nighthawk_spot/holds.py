"""NightHawk's hold on the robot, as the sidecar keeps it: an owner, an id, a sequence and a deadline.

The rules, in the order a Spot integrator signs them off:
- The operator always wins. While a human holds the lease or has paused the mission, a hold is
  answered `unavailable`; if the operator intervenes during NightHawk's hold, the hold is dropped
  and the robot is left to them (never resumed by NightHawk).
- A hold ends. Unrenewed past its deadline (at most `max_hold_s` after the newest request), the
  sidecar releases it itself and raises an alarm.
- Never a hold after its release. Requests of a hold must come with increasing seq; an older or
  repeated one, and any request for a hold already released, is ignored (`stale`) and logged.
- A release is checked first: with E-Stop engaged, motor power off or a fault, the hold ends but
  the robot is not walked on; an alarm says why.
- No call to the robot blocks the rest for long: each is bounded by `rpc_timeout_s`.
"""

from __future__ import annotations

import collections
import concurrent.futures
import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable

from .backends import Backend
from .messages import Action, Holder, Outcome, Release, Request, State

log = logging.getLogger(__name__)

# Released holds remembered, so a replayed request for one stays stale.
_REMEMBERED = 1024


@dataclass(frozen=True)
class Answer:
    ok: bool
    outcome: Outcome
    detail: str


class CallTimeout(RuntimeError):
    pass


class HoldKeeper:
    # How often tick() asks the backend whether the operator holds the robot (an RPC on Spot).
    OPERATOR_CHECK_S = 0.5

    def __init__(
        self,
        backend: Backend,
        on_change: Callable[[State], None] = lambda state: None,
        max_hold_s: float = 120.0,
        rpc_timeout_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        if not (max_hold_s > 0 and rpc_timeout_s > 0):
            raise ValueError(f"max_hold_s {max_hold_s} and rpc_timeout_s {rpc_timeout_s} must be > 0")
        self._backend = backend
        self._on_change = on_change
        self._max_hold_s = max_hold_s
        self._rpc_timeout_s = rpc_timeout_s
        self._clock = clock
        # Calls to the robot run here, so a hung one times out instead of holding everything up; a
        # few workers, so the next call still has one.
        self._calls = concurrent.futures.ThreadPoolExecutor(max_workers=4, thread_name_prefix="robot-call")
        # One change of hold at a time (bounded: every call in it is bounded).
        self._op = threading.Lock()
        # The state itself, for snapshots that never wait on the robot.
        self._lock = threading.Lock()
        self._holder = Holder.NONE
        self._hold_id: str | None = None
        self._deadline = 0.0
        self._released: collections.OrderedDict[str, Release] = collections.OrderedDict()
        self._last_released: tuple[str, Release] | None = None
        self._alarm: str | None = None
        self._seqs: collections.OrderedDict[str, int] = collections.OrderedDict()
        self._operator_since: str | None = None
        self._operator_checked = float("-inf")

    # --- state -------------------------------------------------------------------------------

    def state(self) -> State:
        with self._lock:
            return self._state_locked()

    def _state_locked(self) -> State:
        expires = max(0.0, self._deadline - self._clock()) if self._holder is Holder.NIGHTHAWK else None
        released = self._last_released
        return State(
            hold=self._holder,
            hold_id=self._hold_id if self._holder is Holder.NIGHTHAWK else None,
            expires_in_s=expires,
            released=released[1] if released else None,
            released_id=released[0] if released else None,
            alarm=self._alarm,
            backend=self._backend.name,
        )

    def _changed(self) -> None:
        self._on_change(self.state())

    def _call(self, what: str, fn: Callable[[], object]) -> object:
        future = self._calls.submit(fn)
        try:
            return future.result(timeout=self._rpc_timeout_s)
        except concurrent.futures.TimeoutError:
            raise CallTimeout(f"{what} did not return within {self._rpc_timeout_s:g} s") from None

    def _remember_release(self, hold_id: str, why: Release) -> None:
        self._released[hold_id] = why
        while len(self._released) > _REMEMBERED:
            self._released.popitem(last=False)
        self._last_released = (hold_id, why)

    # --- requests ----------------------------------------------------------------------------

    def handle(self, request: Request) -> Answer:
        with self._op:
            answer = self._handle(request)
        level = logging.INFO if answer.ok else logging.WARNING
        log.log(level, "hold %s seq=%d %s: %s (%s)", request.hold_id, request.seq, request.action.value,
                answer.outcome.value, answer.detail)
        return answer

    def _handle(self, request: Request) -> Answer:
        with self._lock:
            newest = self._seqs.get(request.hold_id)
            if newest is not None and request.seq <= newest:
                return Answer(True, Outcome.STALE, f"seq {request.seq} is not newer than {newest}: ignored")
            self._seqs[request.hold_id] = request.seq
            self._seqs.move_to_end(request.hold_id)
            while len(self._seqs) > _REMEMBERED:
                self._seqs.popitem(last=False)
            released = self._released.get(request.hold_id)
            if released is not None:
                return Answer(True, Outcome.STALE, f"hold {request.hold_id} already ended ({released.value}): ignored")
            current = self._holder is Holder.NIGHTHAWK and self._hold_id == request.hold_id
        if request.action is Action.PAUSE:
            return self._pause(request, current)
        if request.action is Action.RENEW:
            if not current:
                return Answer(True, Outcome.STALE, f"no hold {request.hold_id} to renew")
            self._extend(request)
            return Answer(True, Outcome.RENEWED, f"hold renewed for {self._granted(request):g} s")
        if not current:
            return Answer(True, Outcome.STALE, f"no hold {request.hold_id} to release")
        return self._release(Release.RESUME)

    def _granted(self, request: Request) -> float:
        return min(request.expires_in_s or 0.0, self._max_hold_s)

    def _extend(self, request: Request) -> None:
        with self._lock:
            self._deadline = self._clock() + self._granted(request)
        self._changed()

    def _pause(self, request: Request, current: bool) -> Answer:
        if current:
            self._extend(request)
            return Answer(True, Outcome.HELD, "already held: deadline moved")
        try:
            operator = self._call("checking the lease and mission", self._backend.operator)
        except Exception as err:
            return Answer(False, Outcome.FAILED, f"cannot tell whether the operator holds the robot: {_describe(err)}")
        with self._lock:
            if self._holder is Holder.OPERATOR or operator:
                return Answer(False, Outcome.UNAVAILABLE, str(operator or self._operator_since))
            replacing = self._hold_id if self._holder is Holder.NIGHTHAWK else None
        if replacing is not None:
            # A restarted graph: the robot already stands still for NightHawk; the new hold takes
            # over and the old one is over.
            with self._lock:
                self._released[replacing] = Release.RESUME
                self._hold_id = request.hold_id
                self._deadline = self._clock() + self._granted(request)
            self._changed()
            return Answer(True, Outcome.HELD, f"took over from hold {replacing}")
        try:
            outcome = self._call("pausing", self._backend.pause)
        except Exception as err:
            return Answer(False, Outcome.FAILED, _describe(err))
        if not outcome.ok:
            return Answer(False, Outcome.FAILED, outcome.detail)
        with self._lock:
            self._holder = Holder.NIGHTHAWK
            self._hold_id = request.hold_id
            self._deadline = self._clock() + self._granted(request)
            self._alarm = None
        self._changed()
        return Answer(True, Outcome.HELD, f"{outcome.detail}; held for {self._granted(request):g} s")

    def _release(self, why: Release) -> Answer:
        """Ends NightHawk's hold for `why` and walks the robot on unless that is unsafe."""
        with self._lock:
            hold_id = self._hold_id or "?"
            self._holder = Holder.NONE
            self._hold_id = None
            self._remember_release(hold_id, why)
        try:
            blocker = self._call("checking E-Stop, power and faults", self._backend.release_blocker)
        except Exception as err:
            blocker = f"cannot read E-Stop, power and fault state ({_describe(err)})"
        alarm: str | None = None
        if blocker:
            alarm = f"NightHawk's hold {hold_id} ended ({why.value}) but the robot was not walked on: {blocker}"
            answer = Answer(True, Outcome.RELEASED, alarm)
        else:
            try:
                outcome = self._call("resuming", self._backend.resume)
                ok, detail = outcome.ok, outcome.detail
            except Exception as err:
                ok, detail = False, _describe(err)
            if not ok:
                alarm = f"NightHawk's hold {hold_id} ended ({why.value}) but resuming failed: {detail}"
            answer = Answer(ok, Outcome.RELEASED if ok else Outcome.FAILED, detail)
        if why is Release.EXPIRED and alarm is None:
            alarm = f"NightHawk's hold {hold_id} expired unrenewed: released by the sidecar (is the graph alive?)"
        with self._lock:
            self._alarm = alarm
        if alarm:
            log.error("ALARM: %s", alarm)
        self._changed()
        return answer

    # --- time --------------------------------------------------------------------------------

    def tick(self) -> None:
        """Expiry, and the operator's interventions; call a few times a second."""
        with self._op:
            with self._lock:
                holder = self._holder
                expired = holder is Holder.NIGHTHAWK and self._clock() >= self._deadline
            if expired:
                self._release(Release.EXPIRED)
                return
            now = self._clock()
            if now - self._operator_checked < self.OPERATOR_CHECK_S:
                return
            self._operator_checked = now
            try:
                operator = self._call("checking the lease and mission", self._backend.operator)
            except Exception as err:
                log.warning("cannot check the operator's hold: %s", _describe(err))
                return
            changed = False
            with self._lock:
                if self._holder is Holder.NIGHTHAWK and operator:
                    # The operator intervened: NightHawk's hold is dropped, the robot is theirs.
                    log.warning("the operator intervened during hold %s (%s): dropping it", self._hold_id, operator)
                    self._remember_release(self._hold_id or "?", Release.OPERATOR)
                    self._holder, self._hold_id = Holder.OPERATOR, None
                    self._operator_since = operator
                    changed = True
                elif self._holder is Holder.NONE and operator:
                    self._holder, self._operator_since = Holder.OPERATOR, operator
                    changed = True
                elif self._holder is Holder.OPERATOR and not operator:
                    log.info("the operator no longer holds the robot")
                    self._holder, self._operator_since = Holder.NONE, None
                    changed = True
            if changed:
                self._changed()

    def close(self) -> None:
        """Releases a hold still open (the sidecar is stopping), then stops the call workers."""
        with self._op:
            if self._holder is Holder.NIGHTHAWK:
                self._release(Release.RESUME)
        self._calls.shutdown(wait=False, cancel_futures=True)


def _describe(err: BaseException) -> str:
    text = str(err)
    # The SDK's errors already name their class in their text ("RpcError: ...").
    return text if type(err).__name__ in text else f"{type(err).__name__}: {text}"
