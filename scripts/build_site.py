"""Build the documentation site (MkDocs, Material theme, mkdocstrings) in strict mode.

    .venv/bin/python scripts/build_site.py [OUT]      # default OUT: out/site

Open ``OUT/index.html``. The pages are ``docs/*.md`` (``mkdocs.yml`` lists them); the CLI
reference is generated from the parser by ``docs/hooks/cli_reference.py`` and the API
reference from the docstrings of the public API. Strict mode makes any warning an error: a
broken link, a missing page or a docstring mkdocstrings cannot render. ``tests/test_site.py``
runs the same build into a temporary folder. Needs the ``docs`` extra (in ``dev``).
"""

from __future__ import annotations

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def build(out: str) -> subprocess.CompletedProcess:
    """Run ``mkdocs build --strict`` into ``out``; returns the finished process (its
    ``returncode`` is 0 on success, its ``stderr`` holds MkDocs' log)."""
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    env["PYTHONPATH"] = os.pathsep.join([os.path.join(ROOT, "src"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "--config-file", os.path.join(ROOT, "mkdocs.yml"),
                           "--site-dir", os.path.abspath(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, check=False)


if __name__ == "__main__":
    target = sys.argv[1] if len(sys.argv) > 1 else os.path.join("out", "site")
    done = build(target)
    sys.stderr.write(done.stderr)
    if done.returncode == 0:
        print(f"site: {os.path.abspath(os.path.join(target, 'index.html'))}")
    sys.exit(done.returncode)
