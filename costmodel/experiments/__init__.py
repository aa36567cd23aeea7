"""The thesis's experiments (SPEC §2) reproduced on simulated and public runs.

``run_experiment(name, out, quick=..., workers=...)`` runs one protocol (``protocols``): it
simulates or imports the run pools (``pools``, cached as run files), draws the scenarios
(``scenarios``), plans the trainings (``training_plan``, ``tasks``: cached models), runs them over the
cores (``runner``), scores every case and the ``auto`` choice (``outcomes``), and writes
``TABLE.md`` (``tables``) and the figures (``figures``). docs/results.md holds the results.
"""

from costmodel.experiments.experiment import run_experiment
from costmodel.experiments.protocols import PROTOCOLS, get_protocol

__all__ = ["PROTOCOLS", "get_protocol", "run_experiment"]
