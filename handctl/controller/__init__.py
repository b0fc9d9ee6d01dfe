"""The local manipulation controller (the paper's Fig. 2) and its stages: the
control cycle (:mod:`.control`), contact and pose estimation (:mod:`.estimation`), the slip
answer (:mod:`.slip`), the compiled kernels (:mod:`.kernels`)."""
