"""Adapters to the toolkits trackers are judged with; each needs its optional package.

* :mod:`jaxsal.toolkits.got10k`: a ``got10k.trackers.Tracker`` for the GOT-10k
  toolkit's experiments (``pip install "jaxsal[got10k]"``).
* :mod:`jaxsal.toolkits.trax`: a TraX server for the VOT toolkit
  (``pip install "jaxsal[trax]"``; ``jaxsal trax`` on the command line).

Nothing here is imported by ``import jaxsal``: the core install needs neither package.
See docs/integrations.md for the commands.
"""

__all__: list[str] = []
