"""The thesis's experiments (SPEC §2) reproduced on simulated and public runs.

``run_experiment(name, out, preset=..., workers=...)`` runs one protocol (``protocols``): it
simulates or imports the run pools (``pools``, cached as run files), draws the scenarios
(``scenarios``), plans the trainings (``training_plan``, ``tasks``: cached models), runs them over the
cores (``runner``), scores every case and the ``auto`` choice (``outcomes``), and writes
``TABLE.md`` (``tables``) and the figures (``figures``). docs/results.md holds the results.
The three names are imported on first use: a training's worker process (the runner's pool, a
Ray task) imports only its task's modules (``tasks``), not the figures' and tables' (matplotlib).
"""

from importlib import import_module

_LAZY = {"run_experiment": "costmodel.experiments.experiment", "PROTOCOLS": "costmodel.experiments.protocols",
         "get_protocol": "costmodel.experiments.protocols"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'costmodel.experiments' has no attribute {name!r}")


__all__ = ["PROTOCOLS", "get_protocol", "run_experiment"]
