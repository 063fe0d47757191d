"""A watchdog for the calls the layer cannot bound itself (the policy, the detector): each runs on one
daemon worker thread and the control loop waits for it at most a budget. A call past its budget keeps
running there (Python cannot stop a thread), the step holds still, and the worker counts as busy until
the call ends, so later steps hold too while they go on judging frames. Calls queued behind it (a
reset) run in order once it ends. A daemon thread never keeps the process from exiting on a hung call.
"""

import queue
import threading
import time
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from typing import Any


@dataclass
class Outcome:
    """How a bounded call ended: `value` when it returned, `error` when it raised, `late` when it was
    still running at its deadline (`queued_behind`: an earlier call had not ended); `seconds` waited."""

    value: Any = None
    error: BaseException | None = None
    late: bool = False
    seconds: float = 0.0
    queued_behind: bool = False


class Watchdog:
    def __init__(self, name: str):
        self.name = name
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._last: Future | None = None

    @property
    def busy(self) -> bool:
        """Whether a call submitted earlier has not ended yet."""
        return self._last is not None and not self._last.done()

    def submit(self, fn, *args) -> Future:
        """Queues `fn(*args)` on the worker and returns its future at once."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name=self.name, daemon=True)
            self._thread.start()
        future: Future = Future()
        self._jobs.put((future, fn, args))
        self._last = future
        return future

    @staticmethod
    def wait(future: Future, timeout_s: float | None) -> Outcome:
        """Waits at most `timeout_s` (None: without bound) for `future`."""
        start = time.perf_counter()
        try:
            value = future.result(timeout=timeout_s)
        except FutureTimeout:
            return Outcome(late=True, seconds=time.perf_counter() - start)
        except Exception as error:
            return Outcome(error=error, seconds=time.perf_counter() - start)
        return Outcome(value=value, seconds=time.perf_counter() - start)

    def call(self, timeout_s: float | None, fn, *args) -> Outcome:
        """`fn(*args)` on the worker within `timeout_s` in all: an earlier call still running (a late one,
        a queued reset) is waited for first, and if it does not end in time `fn` is not submitted."""
        start = time.perf_counter()
        if self.busy:
            earlier = self.wait(self._last, timeout_s)
            if earlier.late:
                return Outcome(late=True, seconds=earlier.seconds, queued_behind=True)
        left = None if timeout_s is None else max(0.0, timeout_s - (time.perf_counter() - start))
        outcome = self.wait(self.submit(fn, *args), left)
        outcome.seconds = time.perf_counter() - start
        return outcome

    def close(self) -> None:
        """Lets the worker end after the calls queued so far; does not wait for a hung one."""
        if self._thread is not None:
            self._jobs.put(None)
            self._thread = None

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            future, fn, args = job
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn(*args))
            except BaseException as error:  # handed to the waiting step, which holds still on it
                future.set_exception(error)
