"""Transfer of a teacher robot's cost model to a student robot (thesis §5.3, docs/transfer.md).

:func:`transfer` initialises the student's regressor from the teacher's, puts a 1 × 1
convolution adapter in front when the student observes other feature channels than the
teacher (initialised by channel name, then trained), freezes the first ``l`` layers (thesis
numbering, :meth:`costmodel.model.network.CostNet.layer_list`) and retrains on the student's runs
with the student's window and the generalizing recipe of ``costmodel.train``.
``frozen="auto"`` weighs T0, T4, T8 against a model trained directly on the same runs, on
held-out runs of the student; a transfer that is not demonstrably better is not returned:
the direct model is, and its card says "negative transfer".

Modules: :mod:`.student_network` (the teacher's network with a name-aware adapter),
:mod:`.calibration` (the output scale), :mod:`.split` (fit and validation runs),
:mod:`.variants` (the candidates and the student's recipe), :mod:`.folds` (the cross-fitting
folds of the automatic choice), :mod:`.selection` (the automatic choice), :mod:`.api`
(:func:`transfer`).
"""

from costmodel.learn.transfer.api import AUTO, CANDIDATES, auto_stages, check_frozen, train_candidates, transfer
from costmodel.learn.transfer.calibration import calibrate_output, loss_optimal_shift
from costmodel.learn.transfer.folds import DEFAULT_FOLDS, fold_splits
from costmodel.learn.transfer.selection import Selection, choose, decide, prob_lower_rmse, with_auto_record
from costmodel.learn.transfer.split import chunk_run, student_split
from costmodel.learn.transfer.student_network import student_network, teacher_reference
from costmodel.learn.transfer.variants import (DIRECT, FROZEN_CHOICES, TRANSFER_OPTIONS, Student, make_student,
                                                  train_variant, variant_name)

__all__ = ["AUTO", "CANDIDATES", "DEFAULT_FOLDS", "DIRECT", "FROZEN_CHOICES", "TRANSFER_OPTIONS", "Selection", "Student",
           "auto_stages", "calibrate_output", "check_frozen", "choose", "chunk_run", "decide", "fold_splits", "loss_optimal_shift",
           "make_student", "prob_lower_rmse", "student_network", "student_split", "teacher_reference",
           "train_candidates", "train_variant", "transfer", "variant_name", "with_auto_record"]
