"""Long engine work inside a Blender operator, shared by Enroll, Caricature Texture and Bake.

``BackgroundJob``: the work (a subclass's ``work()``) in a worker thread, with a progress fraction and
message the engine updates, ``cancel()`` for Esc (the engine stops at its next check and writes
nothing), and any exception kept for the main thread. ``run()`` does the same in the calling thread.

``ModalJobMixin``: the operator side. ``run_job(context, job)`` (from ``execute``) starts the job
and returns RUNNING_MODAL, a timer driving the progress bar and the status text; with no event loop
(scripts, tests, ``--background``) it runs the job at once. When the job ends, the UI is cleared and
the operator's ``_finish(context)`` turns the result (or error) into Blender data and reports.
"""

from __future__ import annotations

import threading

import bpy


class BackgroundJob:
    thread_name = "magic-mirror-job"

    def __init__(self):
        self.progress = 0.0
        self.message = "starting"
        self.result = None
        self.error: BaseException | None = None
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None

    def work(self):
        """The engine call; returns the result. Report with ``_on_progress``, stop on ``cancelled``."""
        raise NotImplementedError

    def _on_progress(self, fraction: float, message: str) -> None:
        self.progress, self.message = float(fraction), str(message)

    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def run(self) -> None:
        try:
            self.result = self.work()
            self.progress, self.message = 1.0, "done"
        except BaseException as exc:  # handed to the main thread, which reports or re-raises it
            self.error = exc

    def start(self) -> "BackgroundJob":
        self._thread = threading.Thread(target=self.run, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def cancel(self) -> None:
        self._cancel.set()

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def done(self) -> bool:
        return self._thread is None or not self._thread.is_alive()


class ModalJobMixin:
    """Mix into an Operator that defines ``_finish(context)``; call ``run_job`` from ``execute``."""

    timer_interval = 0.2

    def run_job(self, context, job: BackgroundJob):
        self._job = job
        wm = context.window_manager
        wm.progress_begin(0, 100)
        if bpy.app.background or context.window is None:
            job.run()  # no event loop: run here, then finish
            self._end_ui(context)
            return self._finish(context)
        job.start()
        self._timer = wm.event_timer_add(self.timer_interval, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        context.window_manager.progress_update(int(round(100 * job.progress)))
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(f"Magic Mirror: {job.message} ({100 * job.progress:.0f}%), Esc to cancel")
        if not job.done:
            return {"RUNNING_MODAL"}
        self._end_ui(context)
        return self._finish(context)

    def _job_failed(self, cancelled_message: str, expected: tuple = ()) -> set | None:
        """For ``_finish``: {"CANCELLED"}, reported, when the job was cancelled (a warning) or failed
        with an error that says what to do (``MagicMirrorError`` or one of ``expected``); any other
        error is re-raised (a bug: Blender shows the traceback). None when the job succeeded."""
        from ..magic_mirror_addon.errors import Cancelled, MagicMirrorError

        error = self._job.error
        if isinstance(error, Cancelled):
            self.report({"WARNING"}, cancelled_message)
            return {"CANCELLED"}
        if error is not None:
            if not isinstance(error, (MagicMirrorError, *expected)):
                raise error
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        return None

    def cancel(self, context):
        """Blender ends the modal operator (file closed, window gone): stop the worker (it writes
        nothing once cancelled), remove the timer, clear the status text and the progress bar."""
        job = getattr(self, "_job", None)
        if job is not None:
            job.cancel()
            job.join(timeout=5.0)
        self._end_ui(context)

    def _end_ui(self, context) -> None:
        """Remove the timer, the progress bar and the status text (each once)."""
        wm = context.window_manager
        timer = getattr(self, "_timer", None)
        if timer is not None:
            wm.event_timer_remove(timer)
            self._timer = None
        if not getattr(self, "_progress_ended", False):
            wm.progress_end()
            self._progress_ended = True
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(None)
