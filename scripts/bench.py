"""Time the controller step and the simulations (the ``visadapt bench`` command).

    python scripts/bench.py [--quick] [--json out/bench.json]
"""

from visadapt.cli.bench import main

raise SystemExit(main())
