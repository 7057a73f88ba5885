"""The ``visadapt`` command: the parser and the commands (:mod:`.main`, :mod:`.run`,
:mod:`.common`, :mod:`.compare`, :mod:`.sweep`, :mod:`.envelope`, :mod:`.bench`), argument
checks (:mod:`.args`), output folders (:mod:`.outputs`), signals (:mod:`.interrupts`) and exit
codes (:mod:`.outcome`).

Start-up stays light (``visadapt --help`` loads the parser's modules only): a command imports
the experiments, the simulator and the viewers it runs inside its ``cmd_*`` function.
"""
