"""The hand model and its measures: kinematics (:mod:`.hand`), the grasp matrix and
grasp quality (:mod:`.grasp`), the initial grasp's search (:mod:`.synthesis`), shape fits
(:mod:`.shape`)."""
