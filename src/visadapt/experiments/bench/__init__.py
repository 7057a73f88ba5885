"""``visadapt bench``: a controller step and a simulation against Pinocchio's own cost
(:mod:`.run`, :mod:`.pinocchio`), the servo loop's overhead (:mod:`.servo`), the tables
(:mod:`.tables`)."""
