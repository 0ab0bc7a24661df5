"""gridnav.explore: ``gridnav explore``, a local web page to watch a planner being fooled, cell by cell.

* :mod:`gridnav.explore.explorer`: :class:`~gridnav.explore.explorer.Explorer`, which answers the page's questions
  about a map, and :func:`~gridnav.explore.explorer.make_server`, the server of the page
  (:class:`~gridnav.explore.explorer.ExploreServer`).
* ``gridnav/explore/static/``: the page's static files (``index.html``, ``explore.js``, ``explore.css``).

It imports no study and no command line.
"""

from .explorer import Explorer, ExploreServer, make_server, static_files

__all__ = ["ExploreServer", "Explorer", "make_server", "static_files"]
