"""The viser operator console; talks to the service only through zenoh and REST.

========================  ==========================================================
:mod:`console.app`        ``cdpr console``: wiring, the render loop, the command line
:mod:`console.client`     the REST client (token, view-only) and the request queue
:mod:`console.feed`       state and events from zenoh, with a REST fallback
:mod:`console.scene`      the 3D scene: frame, pulleys, platform, cables by tension, ...
:mod:`console.panels`     e-stop, status, mode, trajectories, tuning, events, plots
:mod:`console.tuning`     gain sliders <-> ``PUT /gains``
:mod:`console.waypoints`  the waypoint editor's format and the planned-path preview
:mod:`console.surface`    the workspace surface, computed once per robot and cached
========================  ==========================================================

It imports :mod:`cdpr` (for drawing), zenoh and HTTP clients -- never :mod:`server`.
"""
