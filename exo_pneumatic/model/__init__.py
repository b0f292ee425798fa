"""The drive model of the paper: geometry, chambers, gravity, profiles, solver, joints."""
