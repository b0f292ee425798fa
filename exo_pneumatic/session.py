"""
``session``: the main job.

Until the simulated exoskeleton session lands (issue 5) this runs the paper reproduction
(``paper`` with no subcommand), as the foundation issue specifies.
"""

from exo_pneumatic import paper_cli


def main(argv=None):
    """Run the paper reproduction and return its exit status."""
    return paper_cli.main(argv)
