"""The matplotlib figures a drawing function made, for tests that check what a figure plots.

The report functions close their figures after saving them; a closed figure is still an object
(it refers to itself through its canvas and axes, so only the cyclic garbage collector frees
it).  :func:`figures_drawn` holds the collector off while ``draw`` runs and returns the figures
that appeared meanwhile: their axes, lines and labels are what was saved.
"""

from __future__ import annotations

import gc


def figures_drawn(draw, *args, **kwargs) -> list:
    """Call ``draw(*args, **kwargs)``; the :class:`matplotlib.figure.Figure` objects it created."""
    from matplotlib.figure import Figure

    gc.collect()
    gc.disable()
    try:
        before = {id(o) for o in gc.get_objects() if isinstance(o, Figure)}
        draw(*args, **kwargs)
        return [o for o in gc.get_objects() if isinstance(o, Figure) and id(o) not in before]
    finally:
        gc.enable()
