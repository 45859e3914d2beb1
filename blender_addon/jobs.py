"""A background job for the add-on: runs tasks on a worker thread, reports progress, can be cancelled.

Pure Python (no ``bpy``): the worker thread only calls the depthkey core, never Blender; the
modal operator polls :meth:`Job.poll` from a timer on the main thread and does all the ``bpy`` work.
"""

from __future__ import annotations

import threading
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable


@dataclass
class Task:
    label: str
    run: Callable[[], Any]


@dataclass
class Job:
    tasks: list[Task]
    done: int = 0
    results: list[Any] = field(default_factory=list)
    error: BaseException | None = None
    error_trace: str = ""
    current: str = ""
    _cancel: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    @property
    def progress(self) -> float:
        return self.done / len(self.tasks) if self.tasks else 1.0

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def cancel(self) -> None:
        """Stop after the task that is running (a frame in progress is finished, not torn)."""
        self._cancel.set()

    def run(self) -> None:
        """Run every task in the calling thread (headless use, tests)."""
        for task in self.tasks:
            if self._cancel.is_set():
                return
            self.current = task.label
            try:
                self.results.append(task.run())
            except BaseException as exc:  # noqa: BLE001 - handed to the main thread
                self.error = exc
                self.error_trace = traceback.format_exc()
                return
            self.done += 1

    def start(self) -> "Job":
        self._thread = threading.Thread(target=self.run, name="depthkey-job", daemon=True)
        self._thread.start()
        return self

    def wait(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)
