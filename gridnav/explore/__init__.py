"""gridnav.explore: ``gridnav explore``, a local web page to watch a planner being fooled, cell by cell.

* :mod:`gridnav.explore.model`: :class:`~gridnav.explore.model.Explorer`, which answers the page's questions about a
  map (paths, judgements, overlays, attacks).
* :mod:`gridnav.explore.server`: :func:`~gridnav.explore.server.make_server`, the server of the page
  (:class:`~gridnav.explore.server.ExploreServer`: one I/O thread and a bounded set of workers).
* ``gridnav/explore/static/``: the page's static files (``index.html``, ``explore.js``, ``explore.css``).

It imports no study and no command line.
"""

from .model import Explorer
from .server import ExploreServer, make_server, static_files

__all__ = ["ExploreServer", "Explorer", "make_server", "static_files"]
