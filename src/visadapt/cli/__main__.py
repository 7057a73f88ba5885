"""``python -m visadapt.cli``: the ``visadapt`` command."""

from .main import command

command()
