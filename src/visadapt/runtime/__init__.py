"""What both closed loops share, the simulator's (:mod:`visadapt.sim`) and the one on a real
arm (:mod:`visadapt.servo`), and no plant: the desired image trajectory (:mod:`.trajectories`,
:mod:`.target`), the camera frames a loop is fed (:mod:`.frames`), the image prediction and
observer (:mod:`.prediction`), the calls to the controller (:mod:`.port`), the bounds
(:mod:`.guard`) and the run's record and files (:mod:`.recorder`, :mod:`.result`,
:mod:`.storage`)."""
