"""Experiments built from the library: scenarios (:mod:`.scenarios`), baseline laws
(:mod:`.baselines`), comparisons (:mod:`.compare`), timing (:mod:`.bench`), random-start
maps (:mod:`.sweep`), the sensing envelope (:mod:`.envelope`), the camera and drive realism
of a run (:mod:`.realism`), the servo loop on a simulated arm (:mod:`.servo_runs`,
:mod:`.fake`) and running many of them (:mod:`.parallel`, :mod:`.limits`)."""
