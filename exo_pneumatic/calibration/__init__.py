"""
Gravity calibration on a running stack (a tool, like ``session``, ``paper`` and ``bag``).

``calibrator`` is the node that holds the joints at set points through the stack's own
interfaces, ``cli`` the ``calibrate`` command and its parameter file.  The fit and
the settle detection are :mod:`exo_pneumatic.control.gravity_calibration`'s.  See
docs/calibration.md.
"""
