"""
The paper reproduction: the ``paper`` executable (``cli``) and its figures (``figures``).

It imports ``model`` only; matplotlib is imported inside ``figures`` when a figure is drawn.
"""

from exo_pneumatic.paper.cli import profiles_json
from exo_pneumatic.paper.figures import write_figures

__all__ = ['profiles_json', 'write_figures']
