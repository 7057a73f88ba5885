"""The ``visadapt`` command: the parser and the commands (:mod:`.main`, :mod:`.run`,
:mod:`.common`, :mod:`.compare`, :mod:`.sweep`, :mod:`.envelope`, :mod:`.bench`), argument
checks (:mod:`.args`), output folders (:mod:`.outputs`), signals (:mod:`.interrupts`) and exit
codes (:mod:`.outcome`). Light: nothing heavy at import."""
