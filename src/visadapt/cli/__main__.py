"""``python -m visadapt.cli``: the ``visadapt`` command."""

import sys

from .main import main

sys.exit(main())
