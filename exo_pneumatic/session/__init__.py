"""
The simulated exoskeleton session, the main job, and its report.

``scenario`` is its timeline, ``script`` the node that plays it on a stack into ``data``,
``cli`` the ``session`` command that runs it all, ``report`` sums it up (numbers,
CSV, JSON, plots).  It may import every layer below.  See docs/session.md.
"""

from exo_pneumatic.session.cli import run_session
from exo_pneumatic.session.data import SessionData
from exo_pneumatic.session.report import summarise
from exo_pneumatic.session.scenario import Scenario

__all__ = ['run_session', 'Scenario', 'SessionData', 'summarise']
