"""
The simulated exoskeleton session, the main job, and its report.

``session`` runs it, ``session_report`` sums it up (numbers, CSV, JSON, plots).  It may import
every layer below.  See docs/session.md.
"""

from exo_pneumatic.session.session import run_session
from exo_pneumatic.session.session import Scenario
from exo_pneumatic.session.session import SessionData
from exo_pneumatic.session.session_report import summarise

__all__ = ['run_session', 'Scenario', 'SessionData', 'summarise']
