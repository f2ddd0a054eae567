"""Seeing motion: stick-figure motion records, self-contained run reports, a 3-D viewer.

    Motion, robot_motion, points_motion    what is drawn: points, segments, arrows over time
    save_motion, load_motion, bounded      ``motion.npz`` in a run directory, and its size rule
    write_report, report_html, project     the run report ``index.html`` and its camera map
    serve_motion, serve_model              a live viewer in the browser (``rbx[viz]``: viser)

The report needs nothing beyond rbx's own dependencies and works offline from the
file alone; the live viewer is optional and loads viser on first use.
"""

from ._motion import MAX_FRAMES as MAX_FRAMES
from ._motion import MAX_TRAJECTORIES as MAX_TRAJECTORIES
from ._motion import Motion as Motion
from ._motion import MotionFileError as MotionFileError
from ._motion import bounded as bounded
from ._motion import end_link as end_link
from ._motion import load_motion as load_motion
from ._motion import points_motion as points_motion
from ._motion import robot_motion as robot_motion
from ._motion import save_motion as save_motion
from ._report import CANVAS_SIZE as CANVAS_SIZE
from ._report import camera_for as camera_for
from ._report import default_camera as default_camera
from ._report import project as project
from ._report import report_html as report_html
from ._report import write_report as write_report
from ._viewer import address as address
from ._viewer import serve_markdown as serve_markdown
from ._viewer import serve_model as serve_model
from ._viewer import serve_motion as serve_motion
