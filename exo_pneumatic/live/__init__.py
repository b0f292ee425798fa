"""
The live view (optional: the ``live`` extra, foxglove-sdk) and the package's layouts.

``view`` is :class:`~exo_pneumatic.live.view.LiveView`, a Foxglove WebSocket server composed
into the stack's executor that forwards the graph's raw CDR and lets a client publish the
command topics; ``layouts`` generates the shipped layouts for Lichtblick, the Foxglove app and
PlotJuggler.  Nothing of the package imports it at module level: ``bringup --foxglove`` and
``session --live`` import the view when it is asked for
(:func:`exo_pneumatic.ros.stack_options.start_live_view`).  See docs/live_view.md.

Nothing is imported here, so that the layouts' generator needs no foxglove-sdk.
"""
