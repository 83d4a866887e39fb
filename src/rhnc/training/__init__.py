"""Training: the ERIM trainer (:mod:`rhnc.training.trainer`), its optimisers, and the aids of issue 19 (the batch
optimiser used as a teacher, :mod:`rhnc.training.teacher`; on-policy closed-loop states,
:mod:`rhnc.training.onpolicy`)."""
