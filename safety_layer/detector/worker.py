"""A detector that scores in its own process, so scoring and the policy do not share Python's GIL.

The safety layer scores a frame on its thread while the policy computes its action on another
(`SafetyLayerConfig.concurrent_detection`). Torch releases the GIL inside its kernels, but a policy of
many small ops (a transformer with a diffusion head) and a detector of several members both spend part
of a step in Python between kernels, and two threads of one process take turns there. In its own
process the detector runs on the other core, and the layer's thread waits on a pipe, which releases the
GIL (docs/decisions/0005-detector-worker-process.md; `eval/bench_layer_overhead.py` measures the two
side by side).

`DetectorProcess` is a drop-in `AnomalyScorer`: the layer calls it as it calls the detector itself. An
error the detector raises in the worker is raised again in the caller (an artifact the loader rejects
as the same `ArtifactError`, naming the file), so the layer holds still as for any detector error; so it
does when the worker died or does not answer within `timeout_s`, after which every call fails
(`DetectorProcessError`). With `call_timeout_s`, a frame's call that takes longer raises
`DetectorTimeout` at that deadline instead, and the worker is kept: the layer holds for that frame and
judges the next one once the worker has caught up.
"""

import builtins
import contextlib
import fcntl
import json
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from safety_layer.detector.artifact import ArtifactError
from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.scorer import AnomalyScorer, CalibratedScorer


class DetectorProcessError(RuntimeError):
    """The worker raised, died or did not answer; the message says which."""


class DetectorTimeout(DetectorProcessError):
    """A call ran past its `call_timeout_s`. The worker is kept: the next call first waits (within its own
    deadline) for the late answer, which it discards, and raises this again while the worker is still busy."""


# Exceptions of this package a worker's error is raised again as, beside the built-in ones.
_ERROR_TYPES = {cls.__name__: cls for cls in (ArtifactError,)}
# The calls of a control step, bounded by `call_timeout_s`; the others by `timeout_s`.
_FRAME_CALLS = ("score_views", "observe")


# Each message on a pipe: its length, then its pickle. Both ends are this module, parent and its own child.
_LENGTH = struct.Struct("!Q")


def _wait(fd: int, writable: bool, deadline: float | None) -> None:
    if deadline is None:
        return
    remaining = max(0.0, deadline - time.monotonic())
    ready = select.select([], [fd], [], remaining) if writable else select.select([fd], [], [], remaining)
    if not any(ready):
        raise TimeoutError


def _widen(fd: int) -> None:
    """Gives a pipe room for a few camera frames, so sending them does not wait for the worker to read."""
    with contextlib.suppress(OSError):  # above this system's pipe-max-size: the default works, only slower
        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, 1 << 20)


def _send(fd: int, message, deadline: float | None = None) -> None:
    """Writes one message; with a deadline, `fd` is non-blocking, so a worker that stopped reading cannot
    stall the caller on a full pipe (frames are larger than a pipe's buffer)."""
    payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    data = memoryview(_LENGTH.pack(len(payload)) + payload)
    while data:
        _wait(fd, True, deadline)
        try:
            data = data[os.write(fd, data):]
        except BlockingIOError:
            continue


class _Reader:
    """Reads messages off a pipe. Bytes of a message a deadline cut short are kept for the next read, so a
    late answer is still read whole and the messages after it stay in step."""

    def __init__(self, fd: int):
        self.fd, self.buffer = fd, bytearray()

    def receive(self, deadline: float | None = None):
        """One message; EOFError when the other end closed, TimeoutError past the deadline."""
        while True:
            if len(self.buffer) >= _LENGTH.size:
                end = _LENGTH.size + _LENGTH.unpack_from(self.buffer)[0]
                if len(self.buffer) >= end:
                    message = pickle.loads(self.buffer[_LENGTH.size:end])
                    del self.buffer[:end]
                    return message
            _wait(self.fd, False, deadline)
            chunk = os.read(self.fd, 1 << 20)
            if not chunk:
                raise EOFError
            self.buffer += chunk


def _describe(detector: CalibratedScorer) -> dict:
    """What the layer reads off a detector without scoring: cheap, fixed until `use_threshold`."""
    debounce = detector.make_debouncer()
    return {"camera_keys": tuple(detector.camera_keys), "state_keys": tuple(detector.state_keys),
            "history_keys": tuple(detector.history_keys), "threshold": float(detector.threshold),
            "threshold_info": dict(detector.threshold_info), "start_threshold": detector.start_threshold,
            "debounce": (debounce.n, debounce.m)}


def _calls(detector: CalibratedScorer) -> dict:
    """The calls the parent may send, by name: the interface's, and the switch of operating point."""
    return {"score_views": detector.score_views, "observe": detector.observe, "reset": detector.reset,
            "use_threshold": detector.use_threshold, "anomaly_maps": detector.anomaly_maps}


def _serve(requests: int, replies: int, directory: str, threshold: str | float | None, torch_threads: int) -> None:
    """The worker's loop: load the detector, answer one call at a time, in order, until the parent closes."""
    import torch

    from safety_layer.detector.multi import load_detector

    torch.set_num_threads(torch_threads)
    try:
        detector = load_detector(directory)
        if threshold is not None:
            detector.use_threshold(threshold)
        _send(replies, ("ok", _describe(detector)))
        calls = _calls(detector)
    except BrokenPipeError:  # the parent closed before the load finished
        return
    except Exception as error:
        _send(replies, ("error", type(error).__name__, str(error), traceback.format_exc()))
        return
    reader = _Reader(requests)
    with torch.inference_mode():
        while True:
            try:
                method, args = reader.receive()
            except EOFError:  # the parent closed the pipe or exited
                return
            try:
                result = calls[method](*args)
                reply = ("ok", (result, _describe(detector) if method == "use_threshold" else None))
            except Exception as error:
                reply = ("error", type(error).__name__, str(error), traceback.format_exc())
            try:
                _send(replies, reply)
            except BrokenPipeError:  # the parent stopped listening (it gave up on this call, or exited)
                return


def _worker_error(kind: str, message: str, worker_traceback: str) -> Exception:
    """The worker's exception as the caller would have got it in-process: the same built-in type (a
    `FileNotFoundError` for a missing detector, a `ValueError` for a bad frame), else a
    `DetectorProcessError`; the worker's traceback is a note on it."""
    cls = _ERROR_TYPES.get(kind, getattr(builtins, kind, None))
    error = (cls(message) if isinstance(cls, type) and issubclass(cls, Exception)
             else DetectorProcessError(f"{kind} in the detector process: {message}"))
    error.add_note(f"raised in the detector process:\n{worker_traceback}")
    return error


def _worker_env() -> dict[str, str]:
    """The parent's environment, with the parent's import path as the worker's: the worker imports
    safety_layer (and the rest) from wherever this process did, an installed wheel, an editable checkout
    or an entry the caller put on sys.path, whatever its working directory (started with -P, the worker
    does not put its working directory first)."""
    path = [os.path.abspath(entry) if entry else os.getcwd() for entry in sys.path]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(dict.fromkeys(path))}


class DetectorProcess(AnomalyScorer):
    """The detector saved in `directory` (any kind `load_detector` reads), at operating point `threshold`
    (None: its default), scoring in a worker process. The worker starts loading at once, and the first
    use waits for it (a fresh interpreter imports torch in several seconds, which the caller can spend
    loading its policy). Call `close` when done (the worker also ends when this process does: its
    requests pipe closes).

    `timeout_s` bounds the load and every call; past it the worker counts as hung: it is stopped, and this
    and every later call raise `DetectorProcessError`. `call_timeout_s` (None: `timeout_s`) bounds a
    control step's calls, `score_views` and `observe` (whose answer the next call reads), so the layer can
    bound its wait by its budget: past it the call raises `DetectorTimeout` and the worker is kept. The
    next call waits for the late answer within its own deadline and discards it (an error a late `observe`
    answered with is raised, as below); while the worker is still busy it raises `DetectorTimeout` again
    without sending anything, until `timeout_s` after the late call, when the worker counts as hung."""

    def __init__(self, directory: str | Path, threshold: str | float | None = None, *, timeout_s: float = 60.0,
                 call_timeout_s: float | None = None, torch_threads: int = 1):
        if not Path(directory).is_dir():  # the loader would say so too, after the worker's imports
            raise FileNotFoundError(f"no detector directory {directory}: train one with safety-train-detector")
        for name, value in (("timeout_s", timeout_s), ("call_timeout_s", call_timeout_s)):
            if value is not None and not (float(value) > 0 and float(value) != float("inf")):
                raise ValueError(f"DetectorProcess {name} must be a finite number of seconds > 0, got {value!r}")
        self.directory, self.timeout_s = str(directory), float(timeout_s)
        self.call_timeout_s = None if call_timeout_s is None else float(call_timeout_s)
        self._broken: str | None = None
        self._loaded: dict | None = None  # the worker's `_describe` of its detector, once it has answered
        # Calls whose answer is still to be read, oldest first: (method, sent at, whether to discard it).
        self._owed: list[tuple[str, float, bool]] = []
        # A fresh interpreter running this module, not multiprocessing's fork (the parent's torch threads and
        # GL contexts would come along) or spawn (which re-imports the caller's main script).
        request_read, request_write = os.pipe()
        reply_read, reply_write = os.pipe()
        self._process = subprocess.Popen(
            [sys.executable, "-P", "-m", __name__, str(request_read), str(reply_write), self.directory,
             json.dumps(threshold), str(torch_threads)], pass_fds=(request_read, reply_write), env=_worker_env())
        os.close(request_read)
        os.close(reply_write)
        os.set_blocking(request_write, False)
        _widen(request_write)
        self._requests, self._replies = request_write, reply_read
        self._reader = _Reader(reply_read)

    def _ready(self) -> dict:
        """The worker's description of its detector, waiting for its load if it has not answered yet."""
        if self._loaded is None:
            if self._broken is not None:
                raise DetectorProcessError(self._broken)
            self._loaded = self._answer("load", time.monotonic() + self.timeout_s)
        return self._loaded

    @property
    def camera_keys(self) -> tuple[str, ...]:
        return self._ready()["camera_keys"]

    @property
    def state_keys(self) -> tuple[str, ...]:
        return self._ready()["state_keys"]

    @property
    def history_keys(self) -> tuple[str, ...]:
        return self._ready()["history_keys"]

    @property
    def threshold(self) -> float:
        return self._ready()["threshold"]

    @property
    def threshold_info(self) -> dict:
        return self._ready()["threshold_info"]

    @property
    def start_threshold(self) -> float | None:
        return self._ready()["start_threshold"]

    def make_debouncer(self) -> NofMDebounce:
        return NofMDebounce(*self._ready()["debounce"])

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return self._call("score_views", views)

    def observe(self, views: dict[str, np.ndarray]) -> None:
        """Sent without waiting for the worker: on a skipped frame the layer needs no answer, and a
        round trip costs more than a chunked policy's queue pop. An error it raised is raised by the next
        call, so the next frame, which the lost history would misjudge, is not judged."""
        self._call("observe", views, wait=False)

    def reset(self) -> None:
        self._call("reset")

    def anomaly_maps(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Mapped in the worker, after the frame's score has been returned; bounded by `timeout_s`, not by
        a frame's `call_timeout_s`, since no decision waits on it (docs/decisions/0027-anomaly-maps.md)."""
        return self._call("anomaly_maps", views)

    def use_threshold(self, method: str | float) -> None:
        self._call("use_threshold", method)

    def _call(self, method: str, *args, wait: bool = True):
        self._ready()  # the load's answer comes first on the pipe
        if self._broken is not None:
            raise DetectorProcessError(self._broken)
        sent = time.monotonic()
        short = method in _FRAME_CALLS and self.call_timeout_s is not None
        deadline = sent + (self.call_timeout_s if short else self.timeout_s)
        self._catch_up(deadline)
        try:
            _send(self._requests, (method, args), deadline)
        except TimeoutError:
            self._fail(self._no_answer(method), kill=True)
        except OSError:
            self._fail(f"the detector process ({self.directory}) exited (code {self._process.poll()}) before {method}")
        if not wait:
            self._owed.append((method, sent, False))
            return None
        if short:
            try:
                reply = self._reader.receive(deadline)
            except TimeoutError:
                self._owed.append((method, sent, True))
                raise DetectorTimeout(f"the detector process ({self.directory}) did not answer {method} within "
                                      f"its call deadline of {self.call_timeout_s:g} s; it goes on, and the next "
                                      "call reads its late answer first") from None
            except EOFError:
                self._fail(self._exited(method))
            result, description = self._result(method, reply)
        else:
            result, description = self._answer(method, deadline)
        if description is not None:
            self._loaded = description
        return result

    def _catch_up(self, deadline: float) -> None:
        """Reads the answers still owed (a late call's, discarded; an `observe`'s, whose error is raised)
        before anything new is sent, so every answer is read in the order its call was made."""
        while self._owed:
            method, sent, discard = self._owed[0]
            hung_at = sent + self.timeout_s
            try:
                reply = self._reader.receive(min(deadline, hung_at))
            except TimeoutError:
                if time.monotonic() >= hung_at:
                    self._fail(self._no_answer(method), kill=True)
                raise DetectorTimeout(f"the detector process ({self.directory}) is still busy with the {method} "
                                      f"of {time.monotonic() - sent:.2f} s ago") from None
            except EOFError:
                self._fail(self._exited(method))
            self._owed.pop(0)
            if reply[0] != "ok" and not discard:
                raise DetectorProcessError(f"{method} of the previous frame raised {reply[1]}: {reply[2]}")

    def _no_answer(self, method: str) -> str:
        return f"the detector process ({self.directory}) did not answer {method} within {self.timeout_s:g} s; it was stopped"

    def _exited(self, method: str) -> str:
        return f"the detector process ({self.directory}) exited (code {self._process.poll()}) during {method}"

    def _answer(self, method: str, deadline: float):
        """The answer to `method` within `deadline`, past which the worker counts as hung."""
        try:
            reply = self._reader.receive(deadline)
        except TimeoutError:
            self._fail(self._no_answer(method), kill=True)
        except EOFError:
            self._fail(self._exited(method))
        return self._result(method, reply)

    def _result(self, method: str, reply):
        if reply[0] == "ok":
            return reply[1]
        _, kind, message, worker_traceback = reply
        if method == "load":
            self._broken = f"the detector process could not load {self.directory}: {kind}: {message}"
            self._stop()
        raise _worker_error(kind, message, worker_traceback)

    def _fail(self, message: str, kill: bool = False):
        self._broken = message
        self._stop(kill)
        raise DetectorProcessError(message)

    def _stop(self, kill: bool = False) -> None:
        """Closing the request pipe ends the worker's loop; one that does not end (or hangs) is killed."""
        os.close(self._requests)
        try:
            if kill:
                self._process.kill()
            self._process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        os.close(self._replies)

    def close(self) -> None:
        """Ends the worker; later calls fail."""
        if self._broken is None:
            self._broken = f"the detector process ({self.directory}) was closed"
            self._stop()

    def __enter__(self) -> "DetectorProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


if __name__ == "__main__":
    # Ctrl-C reaches the whole process group: the parent decides, and its exit closes the pipe.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    request_fd, reply_fd, detector_dir, threshold_json, threads = sys.argv[1:]
    _serve(int(request_fd), int(reply_fd), detector_dir, json.loads(threshold_json), int(threads))
