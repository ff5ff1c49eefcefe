"""flowahead.live: the learner in the robot's control loop, watched in Rerun.

- session.py: :class:`Session`, one call per camera frame (image, command, velocity,
  bump) returning the forecast and every danger signal (:class:`Tick`)
- guard.py: :class:`Guard`, stop then turn away when the main signal alarms
- robot.py: :func:`run_live`, the simulated robot with both in the loop (``flowahead live``)
- viz.py: :class:`RerunLog`, the Rerun entities (rerun-sdk: ``pip install 'flowahead[viz]'``)
- replay.py: a finished demo's held-out run as an .rrd (``flowahead demo --rerun``)
- comparison.py: :func:`compare_guard`, the same worlds without and with the guard
  (its summary and figure: ``evaluation.guard_comparison``)

See docs/architecture.md.
"""

from flowahead.live.comparison import compare_guard
from flowahead.live.guard import Guard
from flowahead.live.robot import LiveSettings, LiveSummary, run_live
from flowahead.live.session import Session, Tick

__all__ = ["Guard", "compare_guard", "LiveSettings", "LiveSummary", "Session", "Tick", "run_live"]
