"""The batch: a whole Kinetic Adhesion Test folder end to end, with cache and reports.

- :func:`katimage.batch.runner.run_batch` ``(folder, *, out=, config=, workers=, force=)
  -> BatchResult``: what ``katimage FOLDER`` runs (see :mod:`katimage.batch.runner` for
  the outputs).
- :func:`katimage.batch.experiment.load_experiment` ``(folder, config=None) -> Experiment``:
  ``kat.toml`` validated, images discovered; :func:`~katimage.batch.experiment.template`.
- :mod:`katimage.batch.cache` (per-image cache), :mod:`katimage.batch.images` (process
  pool), :mod:`katimage.batch.contacts` (RICM), :mod:`katimage.overlay`,
  :mod:`katimage.batch.figures`, :mod:`katimage.batch.html` (report.html).
"""

__all__ = ["run_batch", "load_experiment"]


def __getattr__(name):  # light import: nothing heavy until used
    if name == "run_batch":
        from katimage.batch.runner import run_batch

        return run_batch
    if name == "load_experiment":
        from katimage.batch.experiment import load_experiment

        return load_experiment
    raise AttributeError(f"module 'katimage.batch' has no attribute {name!r}")
