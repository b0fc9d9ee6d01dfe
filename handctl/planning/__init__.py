"""The planners above the controller: the finger gait (:mod:`.gait`), the
exploration of Algorithm 1 (:mod:`.exploration`), the hold predictions (:mod:`.prediction`),
the regrasp plan over a cycle (:mod:`.regrasp`) on the fitted surface (:mod:`.surface`), the
periodic invariant (:mod:`.cycles`) and the closing grasp (:mod:`.closing`)."""
