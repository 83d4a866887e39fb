"""Training aids beside the ERIM objective (:mod:`rhnc.train`): the batch optimiser used as a teacher
(:mod:`rhnc.training.teacher`) and the on-policy closed-loop states (:mod:`rhnc.training.onpolicy`)."""
