"""Build the API reference (HTML) from the docstrings with pdoc; any pdoc warning is an error.

    .venv/bin/python scripts/api_reference.py [OUT]      # default OUT: out/api

Open ``OUT/index.html``. pdoc (the ``dev`` extra) imports every public module of visadapt
(nothing is simulated) and renders Google-style sections and reST roles. tests/test_docs.py
builds it into a temporary folder, so a docstring pdoc cannot process fails the suite.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
import warnings


def modules() -> list[str]:
    """The public modules to give pdoc: ``visadapt`` and every public submodule that its
    package does not already bring in (a package with ``__all__`` shows only those names)."""
    import visadapt

    names = ["visadapt"]
    for info in pkgutil.walk_packages(visadapt.__path__, "visadapt."):
        parts = info.name.split(".")
        if any(p.startswith("_") for p in parts):
            continue
        parent = importlib.import_module(".".join(parts[:-1]))
        if hasattr(parent, "__all__") and parts[-1] not in parent.__all__:
            names.append(info.name)
    return names


def build(out: str) -> str:
    """Render the reference into ``out``; returns the path of its index.html.

    Raises:
        RuntimeError: pdoc warned (an import failed, a docstring or annotation it could not
            process, a module given twice) or failed on a docstring.
    """
    import pdoc
    import pdoc.render

    names = modules()
    for name in names:  # imports first: third-party import-time warnings are not ours
        importlib.import_module(name)
    pdoc.render.configure(docformat="google", show_source=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pdoc.pdoc(*names, output_directory=__import__("pathlib").Path(out))
    mine = [w for w in caught if "pdoc" in (w.filename or "") or issubclass(w.category, UserWarning)]
    if mine:
        raise RuntimeError("pdoc warnings:\n" + "\n".join(f"- {w.message}" for w in mine))
    return os.path.join(out, "index.html")


if __name__ == "__main__":
    target = sys.argv[1] if len(sys.argv) > 1 else os.path.join("out", "api")
    print(f"API reference: {os.path.abspath(build(target))}")
