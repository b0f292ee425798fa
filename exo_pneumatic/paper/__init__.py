"""
The paper reproduction: the ``paper`` executable (``paper_cli``) and its figures (``figures``).

It imports ``model`` only; matplotlib is imported inside ``figures`` when a figure is drawn.
"""

from exo_pneumatic.paper.figures import write_figures
from exo_pneumatic.paper.paper_cli import profiles_json

__all__ = ['profiles_json', 'write_figures']
