"""The kernels and the papermill engine of ``make figures``' runner (:mod:`qcar_lib.pipeline.run_notebooks`).

Two things the runner asks of papermill beyond its defaults, both for speed and neither visible in
what a notebook computes or shows (``make bench`` times both: docs/performance.md, "Where `make figures` spends
its time"):

- :data:`KERNEL_FAST_EXIT`: each kernel freezes its heap at exit, so its interpreter's final
  garbage collections have nothing to walk (and :data:`KERNEL_QUIET`: its log from errors up);
- :func:`engine`: papermill's nbclient engine, writing the executed notebook once, when the run ends
  (or as far as it got, when it stops on an exception), not at every cell's start and end.

The engine also tells a kernel that did not start apart from a notebook that failed: an exception
raised before the first cell started (``zmq.error.ZMQError: Address already in use``, "Kernel died
before replying to kernel_info": the race between choosing a free TCP port and the kernel binding
it, papermill issue #511) comes out as :class:`KernelStartFailed`, which the runner retries once.

Importing this module changes nothing: the engine is registered by :func:`engine`, when a run asks for it.
"""

from __future__ import annotations

__all__ = ["KERNEL_FAST_EXIT", "KERNEL_QUIET", "ENGINE", "engine", "kernel_arguments", "KernelStartFailed"]


class KernelStartFailed(RuntimeError):
    """The kernel failed before any cell of the notebook started: nothing of the notebook ran.

    ``__cause__`` is the original exception (a ``ZMQError``, a ``RuntimeError`` of jupyter_client, ...).
    """

#: passed to every notebook's kernel (``IPKernelApp.exec_lines``, run once at its start, before the first
#: cell): at exit, after every other exit handler, move every object into the garbage collector's
#: permanent generation (``gc.freeze``), so that the interpreter's finalization has nothing to walk. A
#: kernel that has run one of these notebooks otherwise spends most of a second in those collections
#: after papermill's shutdown request (``make bench`` measures it: the kernel's exit). The process ends
#: right after, its memory returned with it; nothing is written at that point (every output is
#: published by the runner, whole, before). The two names are deleted: the notebook's namespace is as without.
KERNEL_FAST_EXIT = "--IPKernelApp.exec_lines=import atexit as _a, gc as _g; _a.register(_g.freeze); del _a, _g"

#: and its log from errors up: a kernel on this machine's loopback otherwise warns, once per notebook,
#: that it runs over TCP without encryption (`make figures` printed it seven times). A cell's error is
#: not the kernel's log: it stays in the notebook and in the runner's FAILED line.
KERNEL_QUIET = "--IPKernelApp.log_level=ERROR"


def kernel_arguments(kernel_name: str) -> list:
    """The extra arguments for a kernel: :data:`KERNEL_FAST_EXIT` and :data:`KERNEL_QUIET` for an
    IPython kernel, none for any other.

    ``IPKernelApp`` options mean nothing to another kernel (a kernelspec whose command is not
    ``ipykernel``), and an unknown kernel name is left for papermill to report.

    Examples
    --------
    >>> kernel_arguments("python3") == [KERNEL_FAST_EXIT, KERNEL_QUIET]
    True
    >>> kernel_arguments("no-such-kernel")
    []
    """
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        argv = KernelSpecManager().get_kernel_spec(kernel_name).argv
    except NoSuchKernel:
        return []
    return [KERNEL_FAST_EXIT, KERNEL_QUIET] if any("ipykernel" in a for a in argv) else []


#: papermill engine of make figures (registered by :func:`engine`)
ENGINE = "qcar-save-at-end"


def engine() -> str:
    """Register and name papermill's nbclient engine, saving the executed notebook once, when the run ends.

    papermill's own manager writes the whole executed notebook (validated, serialised, figures and
    all) at the start and at the end of every cell, on the path of the run: in 04, with its 27 figures
    inline, a large part of the runner's own CPU time. Here the manager writes it when the
    run ends: papermill writes the finished notebook itself, or the failed one with its error, and a
    run that stops on an exception (an interruption, a dead kernel) is written as far as it got, with
    every output received, before the exception goes on, so ``build/failed/`` keeps its partly executed
    copy (``tests/test_make.py``). Leans on papermill 2's ``Engine.execute_notebook`` and
    ``NotebookExecutionManager.save``; the engine interface itself is papermill's documented extension point.

    Returns
    -------
    str
        The engine's name, for ``papermill.execute_notebook(..., engine_name=...)``.

    Examples
    --------
    >>> from papermill.engines import papermill_engines
    >>> papermill_engines.get_engine(engine()).__name__
    'Engine'
    """
    from papermill.engines import NBClientEngine, NotebookExecutionManager, papermill_engines

    class SaveAtEnd(NotebookExecutionManager):
        cells_started = 0

        def save(self, final: bool = False, **kwargs):  # papermill calls save() at each cell's start and end
            if final:
                super().save(**kwargs)

        def cell_start(self, cell, cell_index=None, **kwargs):  # called once the kernel is up, before each cell
            self.cells_started += 1
            return super().cell_start(cell, cell_index, **kwargs)

    class Engine(NBClientEngine):
        @classmethod
        def execute_notebook(cls, nb, kernel_name, output_path=None, progress_bar=True, log_output=False,
                             autosave_cell_every=30, **kwargs):
            nb_man = SaveAtEnd(nb, output_path=output_path, progress_bar=progress_bar, log_output=log_output,
                               autosave_cell_every=autosave_cell_every)
            nb_man.notebook_start()
            try:
                cls.execute_managed_notebook(nb_man, kernel_name, log_output=log_output, **kwargs)
            except Exception as exc:
                nb_man.save(final=True)  # as far as it got: the partly executed copy of a failed run
                if not nb_man.cells_started:
                    raise KernelStartFailed(f"{type(exc).__name__}: {exc}") from exc
                raise
            except BaseException:
                nb_man.save(final=True)
                raise
            finally:
                nb_man.cleanup_pbar()
                nb_man.notebook_complete()
            return nb_man.nb

    papermill_engines.register(ENGINE, Engine)
    return ENGINE
