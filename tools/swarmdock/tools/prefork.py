"""Warm starts: service processes forked from an interpreter that has already imported them.

A ``swarmdock`` service process spends ~1.5 CPU s importing numpy, OpenCV, onnxruntime,
pydantic, filterpy (and with it SciPy) and Zenoh before it does anything. A Monte Carlo run
starts a fresh stack per trial, so that cost came with every trial (~12 % of a lockstep
trial's CPU). A :class:`Preforker` starts one interpreter (the *zygote*) that imports every
service module once and then forks a child per process asked for; the child runs the
command line exactly as ``python -m swarmdock.tools ARGS`` would, with its own environment,
log file and exit status.

Forking is safe here because the zygote does nothing but import: it opens no Zenoh session,
no onnxruntime session and runs no OpenCV or BLAS work, and its only Python thread is the one
that forks. The environment the zygote starts with is fixed (``PYTHONHASHSEED`` among it: a
lockstep run needs the hash order of a fresh ``PYTHONHASHSEED=0`` interpreter), so a child is
only forked for a request with the same environment; any other goes through ``subprocess``.

The protocol between the caller and the zygote is one JSON object a line over two pipes:
``{"id", "argv", "env", "log"}`` asks for a child; ``{"id", "pid"}`` or ``{"id", "error"}``
answers; ``{"pid", "status"}`` says a child exited (its ``os.wait`` status).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from typing import IO, Any

#: the modules every child needs, imported once by the zygote
PRELOAD = ("swarmdock.tools.cli", "swarmdock.tools.host")


def service_modules(services: Sequence[str]) -> list[str]:
    """What the zygote imports for children that run these services (and ``swarmdock
    host``): each service's module, as ``host`` would import it."""
    from swarmdock.tools.cli import COMMANDS

    return [*PRELOAD, *(COMMANDS[s].target.partition(":")[0] for s in services)]


class PreforkError(RuntimeError):
    """The zygote could not start a child (or is gone)."""


def die_with_parent() -> None:
    """In a child (between fork and exec, or after a fork): SIGTERM when its parent dies."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class ForkedProcess:
    """A child of the zygote, with the part of :class:`subprocess.Popen` a stack uses."""

    def __init__(self, owner: Preforker, pid: int, args: list[str]) -> None:
        self._owner = owner
        self.pid = pid
        self.args = args
        self.returncode: int | None = None
        #: its exit code, once the zygote has said (set by the owner's reader)
        self.exit_code: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = self._owner._exit_of(self, 0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            code = self._owner._exit_of(self, timeout)
            if code is None:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            self.returncode = code
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:  # never a pid that was reaped (and may be reused)
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class Children:
    """Which child of the zygote a pid is now, and what each one exited with.

    The kernel reuses a pid once its process is reaped (``pid_max`` is 32768 here, and every
    thread takes one too), so an exit is the process's that held the pid when the zygote
    reaped it, never the pid's: a long Monte Carlo run forks hundreds of children, and a
    child that got an earlier one's pid read as exited at once with that one's status. The
    zygote says a child's pid before it can say that child's exit, and the reader takes its
    lines in order, so the pid names the right child whenever an exit arrives."""

    def __init__(self) -> None:
        self._live: dict[int, ForkedProcess] = {}

    def started(self, proc: ForkedProcess) -> ForkedProcess:
        self._live[proc.pid] = proc  # a reused pid: the child before it was reaped already
        return proc

    def exited(self, pid: int, code: int) -> None:
        proc = self._live.pop(pid, None)
        if proc is not None:  # (a pid not ours, or said twice: nothing to record)
            proc.exit_code = code


class Preforker:
    """One zygote and the children it forked for this process (thread-safe)."""

    def __init__(self, env: Mapping[str, str], preload: Sequence[str] = PRELOAD) -> None:
        self.env = dict(env)
        req_r, self._req_w = os.pipe()
        self._resp_r, resp_w = os.pipe()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "swarmdock.tools.prefork", str(req_r), str(resp_w), *preload],
            pass_fds=(req_r, resp_w),
            env=self.env,
            preexec_fn=die_with_parent,
        )
        os.close(req_r)
        os.close(resp_w)
        self._req = os.fdopen(self._req_w, "w", buffering=1)
        self._resp = os.fdopen(self._resp_r, "r", buffering=1)
        self._lock = threading.Lock()
        self._cond = threading.Condition()
        self._answers: dict[int, dict[str, Any]] = {}
        self._asked: dict[int, list[str]] = {}
        self._children = Children()
        self._next_id = 0
        self._gone = False
        self._said: set[str] = set()
        self._reader = threading.Thread(target=self._read, name="prefork", daemon=True)
        self._reader.start()

    def matches(self, env: Mapping[str, str]) -> bool:
        """Whether a child with this environment can be forked (else: start it as usual; the
        first time, said on stderr with the variables that differ)."""
        if self._gone:
            self._say_once("the zygote exited: processes start as fresh interpreters")
            return False
        differ = sorted(k for k in {*env, *self.env} if env.get(k) != self.env.get(k))
        if differ:
            self._say_once(
                "a process's environment differs from the zygote's in "
                + ", ".join(differ[:5])
                + (f" (+{len(differ) - 5} more)" if len(differ) > 5 else "")
                + ": it starts as a fresh interpreter"
            )
        return not differ

    def _say_once(self, line: str) -> None:
        if line not in self._said:
            self._said.add(line)
            print(f"swarmdock: warm starts: {line}", file=sys.stderr)

    def spawn(self, argv: Sequence[str], *, log: str | None = None) -> ForkedProcess:
        """A child running ``python -m swarmdock.tools *argv`` (output appended to ``log``, or
        to this process's own stdout and stderr)."""
        with self._lock:
            self._next_id += 1
            rid = self._next_id
            with self._cond:
                self._asked[rid] = ["swarmdock", *argv]
            try:
                self._req.write(json.dumps({"id": rid, "argv": list(argv), "log": log}) + "\n")
            except OSError as exc:
                raise PreforkError(f"the zygote is gone ({exc})") from None
        with self._cond:
            while rid not in self._answers:
                if self._gone:
                    raise PreforkError("the zygote exited")
                self._cond.wait(1.0)
            answer = self._answers.pop(rid)
        if "error" in answer:
            raise PreforkError(str(answer["error"]))
        proc: ForkedProcess = answer["proc"]
        return proc

    def _exit_of(self, proc: ForkedProcess, timeout_s: float | None) -> int | None:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while proc.exit_code is None:
                if self._gone:
                    return -int(signal.SIGKILL)  # with the zygote gone, its children die too
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                self._cond.wait(0.5 if left is None else min(left, 0.5))
            return proc.exit_code

    def _read(self) -> None:
        for line in self._resp:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            with self._cond:
                if "status" in msg:
                    code = os.waitstatus_to_exitcode(int(msg["status"]))
                    self._children.exited(int(msg["pid"]), code)
                else:
                    rid = int(msg["id"])
                    args = self._asked.pop(rid, ["swarmdock"])
                    if "pid" in msg:  # in the reader, before any exit it may say next
                        msg["proc"] = self._children.started(
                            ForkedProcess(self, int(msg["pid"]), args)
                        )
                    self._answers[rid] = msg
                self._cond.notify_all()
        with self._cond:
            self._gone = True
            self._cond.notify_all()

    def close(self) -> None:
        """Stop the zygote (children still running get SIGTERM from their death signal)."""
        with contextlib.suppress(OSError):
            self._req.close()
        try:
            self._proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._reader.join(2.0)
        with contextlib.suppress(OSError):
            self._resp.close()

    def __enter__(self) -> Preforker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- the zygote ---------------------------------------------------------------------------------
def _child(argv: list[str], log: str | None, fds: Sequence[int]) -> None:
    """In the forked child: become ``python -m swarmdock.tools *argv``; never returns."""
    code = 1
    try:
        for fd in fds:
            os.close(fd)
        signal.set_wakeup_fd(-1)
        for sig in (signal.SIGCHLD, signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        die_with_parent()
        if log is not None:
            out = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            os.dup2(out, 1)
            os.dup2(out, 2)
            os.close(out)
        sys.argv = [sys.argv[0], *argv]
        from swarmdock.tools import cli

        cli.run()  # leaves by os._exit (a service) or SystemExit
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:  # said on the child's stderr; exit status 1
        import traceback

        traceback.print_exc()
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def zygote(req_fd: int, resp_fd: int, preload: Sequence[str]) -> int:
    for name in preload:
        importlib.import_module(name)
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the caller stops the zygote, not Ctrl-C
    resp: IO[str] = os.fdopen(resp_fd, "w", buffering=1)
    buf = ""
    open_ = True
    children: set[int] = set()
    while open_ or children:
        ready, _, _ = select.select([req_fd, wake_r] if open_ else [wake_r], [], [], 1.0)
        if wake_r in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(wake_r, 4096)
        while children:  # reap every child that exited
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                children.clear()
                break
            if pid == 0:
                break
            children.discard(pid)
            with contextlib.suppress(OSError):
                resp.write(json.dumps({"pid": pid, "status": status}) + "\n")
        if open_ and req_fd in ready:
            chunk = os.read(req_fd, 65536).decode()
            if not chunk:
                open_ = False  # the caller closed: exit once the children have
                continue
            buf += chunk
            while "\n" in buf:
                line, buf = buf.split("\n", 1)
                ask = json.loads(line)
                try:
                    pid = os.fork()
                except OSError as exc:
                    resp.write(json.dumps({"id": ask["id"], "error": str(exc)}) + "\n")
                    continue
                if pid == 0:
                    _child(list(ask["argv"]), ask.get("log"), (req_fd, resp_fd, wake_r, wake_w))
                children.add(pid)
                resp.write(json.dumps({"id": ask["id"], "pid": pid}) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(zygote(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3:]))
