"""swarmdock: autonomous docking and wireless energy sharing for marine robot swarms.

The distribution maps the repository's top-level folders (``schemas/``, ``services/``,
``edge/``, ``swarm/``, ``dashboards/``) under this one namespace, so nothing bare like
``services`` lands in site-packages.
"""

__version__ = "0.1.0"
