"""Views of a run: the Meshcat scene, live or as a self-contained HTML page (:mod:`.viewer`,
:mod:`.scene`, :mod:`.server`, :mod:`.screenshot`) and the matplotlib figures (:mod:`.plots`,
:mod:`.estimates`). Meshcat and matplotlib are imported inside the functions."""

from .screenshot import screenshot_html
from .viewer import record_html, show_live

__all__ = ["record_html", "show_live", "screenshot_html"]
