"""``dsmod view``: a 3-D view of the robot, the scene and the learned skill in the browser, live from the LCM
loop or replayed from a log or an experiment's run.

The drawing library is viser (an optional extra, ``pip install -e .[view]``): a Python server whose web client
ships inside the wheel (nothing is fetched at run time, no CDN), with a scene API (meshes, batched
instances, lines, labels) and a panel (sliders, buttons, uPlot charts); the client reports its camera,
which the browser tests use to project the robot's FK hand position onto the screenshot. Modules:

* :mod:`.record` — the data: a :class:`~.record.Recording` of the loop's messages, frame by frame (a frame
  is one joint state), from a live bus or an LCM log;
* :mod:`.geometry` — the robot's links from its description, the scenes, obstacles, link clearances;
* :mod:`.skill` — the learned skill: the GMR mean path, the reference controller's path for the goal, the
  Σ̂ tube;
* :mod:`.server` — the viser view;
* :mod:`.live`, :mod:`.tap` — live sources (this namespace's bus; a ``dsmod sim`` loop in its own);
* :mod:`.experiment` — one situation of a ``dsmod experiment bucket --json`` file, re-run through the loop;
* :mod:`.mcap_export` — a log as MCAP with Foxglove schemas (``--mcap``);
* :mod:`.service` — :class:`~.service.Service`, one view served until interrupted, and the log commands.

:class:`Service` serves one view: it prints ``serving on http://127.0.0.1:P/`` as the command's first line of
output, opens a browser where there is a display (unless told not to), and serves until interrupted:
Ctrl-C ends it with status 130 (``dsmod: interrupted``), SIGTERM cleanly with 0 (``dsmod sim --view``: with the
run's status). This package's modules import each other, never the package itself: it only gathers their
public names.
"""

from __future__ import annotations

from .live import serve_live, sim_with_view
from .server import ViewError, check_port
from .service import DEFAULT_PORT, Service, default_demos, export_log, robot_for, scene_for, serve, serve_log

__all__ = ["DEFAULT_PORT", "Service", "ViewError", "check_port", "default_demos", "export_log", "robot_for",
           "scene_for", "serve", "serve_live", "serve_log", "sim_with_view"]
