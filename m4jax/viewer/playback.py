"""Playback of a closed-loop run log: robot pose, trail and point cloud per frame, with a timeline.

:func:`run_frame` is the pure part (what frame ``i`` shows); :class:`Playback` wires it to a timeline
slider and a play checkbox in a :class:`~m4jax.viewer.app.ViewerApp`.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np

from m4jax.viewer import scene as sc
from m4jax.viewer.io import RunLog

ROBOT_DIMS = (0.7, 0.45, 0.2)
"""Box drawn for the robot: length (x), width (y), height (z) in metres (M4 is ~70 cm long)."""


@dataclasses.dataclass(frozen=True)
class Frame:
    """What the viewer shows at one frame of a run."""

    index: int
    time_s: float
    position: np.ndarray
    """(3,) world x, y, z."""
    wxyz: np.ndarray
    """(4,) unit quaternion."""
    mode: str
    trail: dict[str, np.ndarray]
    """Mode -> (n, 2, 3) segments of the path driven/flown up to this frame."""
    cloud: np.ndarray
    """(k, 3) points of this frame (empty if the log has none)."""


def run_frame(run: RunLog, i: int) -> Frame:
    """Frame ``i`` of a run (clamped into range): the pose, the ``(i+1, 3)`` trail and the frame's ``(k, 3)``
    points. The trail edge from frame j to j+1 takes frame j's mode."""
    i = int(np.clip(i, 0, len(run.times) - 1))
    pos = run.poses[: i + 1, :3]
    trail: dict[str, list] = {}
    for j in range(i):
        trail.setdefault(run.modes[j], []).append(pos[j : j + 2])
    trail_arr = {m: np.asarray(v, np.float32).reshape(-1, 2, 3) for m, v in trail.items()}
    q = run.poses[i, 3:]
    q = q / np.linalg.norm(q) if np.linalg.norm(q) > 0 else np.array([1.0, 0.0, 0.0, 0.0])
    cloud = np.zeros((0, 3), np.float32)
    if run.cloud_points is not None:
        cloud = run.cloud_points[run.cloud_frame == i]
    return Frame(i, float(run.times[i]), run.poses[i, :3].copy(), q, run.modes[i], trail_arr, cloud)


class Playback:
    """Timeline GUI for a run inside a viewer app."""

    def __init__(self, app, run: RunLog):
        self.app, self.run = app, run
        gui = app.server.gui
        self._stop = threading.Event()
        t = len(run.times)
        with gui.add_folder("Playback"):
            self.gui_frame = gui.add_slider("frame", 0, max(t - 1, 1), 1, 0, disabled=t < 2)
            self.gui_play = gui.add_checkbox("play", False)
            self.gui_speed = gui.add_slider("speed (x real time)", 0.25, 8.0, 0.25, 1.0)
            self.gui_info = gui.add_markdown("")
        self._clock = float(run.times[0])
        self.gui_frame.on_update(lambda _: app._guard(lambda: self._on_frame(int(self.gui_frame.value))))
        self._trail_nodes: list = []
        if run.plan is not None and app.map is not None:
            app._show_plan(run.plan, None)
        if run.status:
            app.message(f"run status: {run.status}", error=run.status.startswith("crash"))
        self.show(0)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def show(self, i: int) -> Frame:
        """Draw frame ``i`` (robot, trail, cloud) in the scene; returns it."""
        f = run_frame(self.run, i)
        scene = self.app.server.scene
        color = sc.mode_color(f.mode)
        scene.add_frame("/robot", wxyz=tuple(f.wxyz), position=tuple(f.position), axes_length=0.4, axes_radius=0.02)
        scene.add_box("/robot/body", color=color, dimensions=ROBOT_DIMS)
        for node in self._trail_nodes:
            node.remove()
        self._trail_nodes = [
            scene.add_line_segments(f"/trail/{m}", seg, sc.mode_color(m), thickness=0.05) for m, seg in f.trail.items() if len(seg)
        ]
        if self.run.cloud_points is not None:
            z = f.cloud[:, 2] if len(f.cloud) else np.zeros(0)
            rgb = sc.layer_colors(z[None, :], "elevation").rgb[0] if len(z) else np.zeros((0, 3), np.uint8)
            scene.add_point_cloud("/cloud", f.cloud, rgb, point_size=0.04)
        extra = ""
        for key, label, fmt in (("tasks", "task", "s"), ("energy_model_J", "energy (model)", ".0f"), ("energy_actuator_J", "energy (actuators)", ".0f")):
            if key in self.run.per_frame:
                v = self.run.per_frame[key][f.index]
                extra += f" · {label} {v:{fmt}}" + (" J" if key.startswith("energy") else "")
        self.gui_info.content = f"t = {f.time_s:.2f} s · frame {f.index + 1}/{len(self.run.times)} · mode **{f.mode}**{extra}"
        self.frame = f
        return f

    def _on_frame(self, i: int) -> None:
        if self.run.frame_at(self._clock) != i:  # moved by hand: the play clock jumps there
            self._clock = float(self.run.times[i])
        self.show(i)

    def _loop(self) -> None:
        """Advance the timeline at ``speed`` x real time while 'play' is ticked."""
        last, end = time.perf_counter(), len(self.run.times) - 1
        while not self._stop.wait(0.05):
            now = time.perf_counter()
            dt, last = now - last, now
            if not self.gui_play.value:
                continue
            if int(self.gui_frame.value) >= end:  # replay from the start
                self._clock = float(self.run.times[0]) - dt * float(self.gui_speed.value)
            self._clock += dt * float(self.gui_speed.value)
            j = self.run.frame_at(self._clock)
            if j != int(self.gui_frame.value):
                self.gui_frame.value = j
            if j >= end:
                self.gui_play.value = False

    def stop(self) -> None:
        """Stop the playback thread."""
        self._stop.set()
