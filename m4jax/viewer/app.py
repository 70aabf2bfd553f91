"""The viser app: terrain mesh coloured by a layer, the plan by mode, draggable start/goal, click-to-set
goal, energy-model sliders that replan live, a message panel, and run playback.

Everything drawn comes from the pure functions in :mod:`m4jax.viewer.scene`; the app only holds state and
wires GUI events to them. What the server holds (``app.plan``, ``app.path``, ``app.messages``) is what the
tests inspect.
"""

from __future__ import annotations

import dataclasses
import threading
import time
import traceback
from collections.abc import Callable

import numpy as np

from m4jax.planning.calibrated import calibrated_modes
from m4jax.planning.modes import EnergyModel
from m4jax.planning.unknown import DEFAULT_POLICY, POLICIES, check_policy, close_scores, closed_to_ground, fill_heights
from m4jax.viewer import scene as sc
from m4jax.viewer.io import MapData, RunLog, load_map
from m4jax.viewer.layers import map_layers, plan_layers

_MAX_MESSAGES = 6


def _srgb_to_linear(rgb: np.ndarray) -> np.ndarray:
    """three.js treats glTF vertex colours as linear and encodes the output as sRGB; pre-linearise so the
    page shows the colormap's own colours."""
    c = rgb.astype(np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return (lin * 255.0 + 0.5).astype(np.uint8)


def _default_planner():
    from m4jax.planning import plan

    return plan


def _default_traversability(m: MapData, energy: EnergyModel, unknown: str = DEFAULT_POLICY) -> dict[str, np.ndarray]:
    """``{layer: (H, W) score}`` for the energy model's ground layers: the planner's default
    (:func:`m4jax.traversability.default_traversability`), computed once per map so that replanning does not redo
    it and the page shows exactly what the planner sees. Cells outside ``m.valid`` that the ``unknown`` policy
    closes to the ground score 0 (:func:`m4jax.planning.unknown.closed_to_ground`)."""
    from m4jax.traversability import default_traversability

    names = sorted({md.traversability for md in energy.modes if md.ground and md.traversability is not None})
    if not names:
        return {}
    scores = {k: np.asarray(v) for k, v in default_traversability(m.height, m.grid, names).items()}
    if m.valid is not None:
        scores = close_scores(scores, closed_to_ground(unknown, m.valid))
    return scores


class ViewerApp:
    """A running viewer. Build it with :func:`m4jax.viewer.show` or the ``m4jax view`` command."""

    def __init__(
        self,
        map: MapData | None,
        *,
        plan=None,
        run: RunLog | None = None,
        energy: EnergyModel | None = None,
        traversability: dict[str, np.ndarray] | None = None,
        planner: Callable | None = None,
        plan_on_start: bool = True,
        host: str = "127.0.0.1",
        port: int = 0,
        error: str | None = None,
        unknown: str = DEFAULT_POLICY,
    ):
        import viser

        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.scene.set_up_direction("+z")
        self.unknown = check_policy(unknown)
        """Unknown-cell policy (:mod:`m4jax.planning.unknown`) applied to a map's unobserved cells."""
        self.energy = energy or calibrated_modes()
        self._base_energy = self.energy
        self._planner = planner
        self.start = self.goal = None
        self.traversability = None
        self._lock = threading.Lock()
        self._plan_lock = threading.Lock()
        self._pending = False
        self.messages: list[str] = []
        self.map: MapData | None = None
        self.plan = None
        self.path: dict[str, np.ndarray] = {}
        self.switches = np.zeros((0, 3), np.float32)
        self.plan_ms: float | None = None
        self.plan_count = 0
        self.layers: dict[str, np.ndarray] = {}
        self._path_nodes: list = []
        self._mesh = None
        self._build_gui()
        if error:
            self.message(error, error=True)
        self.playback = None
        if map is not None:
            self._guard(lambda: self.set_map(map, traversability=traversability, replan=False))
        if plan is not None and self.map is not None:
            self._guard(lambda: self._show_plan(plan, None))
        elif self.map is not None and plan_on_start:
            self._guard(self.replan)
        if run is not None:
            from m4jax.viewer.playback import Playback

            self.playback = Playback(self, run)

    # ---------------------------------------------------------------- GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Map"):
            self.gui_layer = gui.add_dropdown("layer", ("elevation",), initial_value="elevation")
            self.gui_legend = gui.add_markdown("")
            self.gui_map_path = gui.add_text("map file", initial_value="")
            self.gui_load = gui.add_button("Load map")
        with gui.add_folder("Energy model"):
            e = self.energy
            fly = next((m for m in e.modes if m.name == "fly"), None)
            drive = next((m for m in e.modes if m.name == "drive"), None)
            morph = e.switches[0].energy_J if e.switches else 150.0
            self.gui_fly = gui.add_slider("fly power (W)", 1.0, 3000.0, 1.0, fly.power_W if fly else 60.0, disabled=fly is None)
            self.gui_drive = gui.add_slider("drive power (W)", 0.5, 60.0, 0.5, drive.power_W if drive else 1.0, disabled=drive is None)
            self.gui_morph = gui.add_slider("morph cost (J)", 10.0, 1000.0, 10.0, max(morph, 10.0))
            # a slider left where it started keeps the model's own number (a slider's step may round it)
            self._slider0 = {"fly": self.gui_fly.value, "drive": self.gui_drive.value, "morph": self.gui_morph.value}
            self.gui_clear = gui.add_slider("clearance (m)", 0.1, 3.0, 0.05, e.clearance_m)
            self.gui_live = gui.add_checkbox("replan live", True)
        with gui.add_folder("Plan"):
            self.gui_plan = gui.add_button("Plan")
            self.gui_summary = gui.add_markdown("no plan yet")
        self.gui_messages = gui.add_markdown("**messages**: none")

        self.gui_layer.on_update(lambda _: self._guard(self._draw_terrain))
        self.gui_load.on_click(lambda _: self._guard(self._load_clicked))
        self.gui_plan.on_click(lambda _: self._guard(self.replan))
        for s in (self.gui_fly, self.gui_drive, self.gui_morph, self.gui_clear):
            s.on_update(lambda _: self._guard(self._energy_changed))
        self.server.scene.on_click()(lambda ev: self._guard(lambda: self._clicked(ev.ray_origin, ev.ray_direction)))

    def _guard(self, fn) -> None:
        """Run a GUI callback; any error becomes a message in the page, never a dead server."""
        try:
            fn()
        except Exception as err:
            self.message(f"{type(err).__name__}: {err}", error=True)
            traceback.print_exc()

    def message(self, text: str, error: bool = False) -> None:
        """Show a line in the page's message panel (newest first)."""
        line = ("⚠ " if error else "") + text
        with self._lock:
            self.messages = [line, *self.messages][:_MAX_MESSAGES]
            self.gui_messages.content = "**messages**\n\n" + "\n\n".join(f"- {m}" for m in self.messages)

    # ---------------------------------------------------------------- map
    def set_map(self, m: MapData, traversability: dict[str, np.ndarray] | None = None, replan: bool = True) -> None:
        """Show a new height map (start/goal from the file, else 10 % and 90 % across x, mid y)."""
        g = m.grid
        if m.valid is not None and not m.valid.all():  # the policy's heights: drawn as the planner sees them
            m = dataclasses.replace(m, height=fill_heights(self.unknown, m.height, m.valid, g.resolution,
                                                           upper_bound=m.upper_bound))
        start = m.start or (g.origin[0] + 0.1 * g.size[0], g.center[1])
        goal = m.goal or (g.origin[0] + 0.9 * g.size[0], g.center[1])
        trav = traversability if traversability is not None else _default_traversability(m, self.energy, self.unknown)
        self.layers = map_layers(m.height, g, m.variance, trav, m.valid)
        self.map, self.start, self.goal = m, tuple(map(float, start)), tuple(map(float, goal))
        self.traversability = trav or None
        self._set_layer_options()
        self._draw_terrain()
        self._draw_endpoints()
        self._set_camera()
        self._show_plan(None, None)
        if m.variance is None:
            self.message(f"map {m.name!r} {g.shape[0]}x{g.shape[1]} cells at {g.resolution} m; variance is 0 (ground truth)")
        if m.valid is not None and not m.valid.all():
            self.message(f"map {m.name!r}: {int((~m.valid).sum())} unobserved cells (grey in variance), policy "
                         f"{self.unknown}: {POLICIES[self.unknown]}")
        if replan:
            self.replan()

    def _set_layer_options(self) -> None:
        names = tuple(self.layers)
        current = self.gui_layer.value
        self.gui_layer.options = names
        self.gui_layer.value = current if current in names else names[0]

    def _draw_terrain(self) -> None:
        import trimesh

        if self.map is None:
            return
        m, name = self.map, self.gui_layer.value
        stride = sc.mesh_stride(m.grid.shape)
        verts, faces = sc.terrain_mesh(m.height, m.grid, stride)
        colors = sc.layer_colors(self.layers[name], name)
        rgb = colors.rgb[::stride, ::stride].reshape(-1, 3)
        rgba = np.concatenate([_srgb_to_linear(rgb), np.full((len(rgb), 1), 255, np.uint8)], 1)
        mesh = trimesh.Trimesh(verts, faces, vertex_colors=rgba, process=False)
        self._mesh = self.server.scene.add_mesh_trimesh("/terrain", mesh)
        self.mesh_colors = colors
        unit = {"elevation": "m", "variance": "m²", "observed": "", "traversability": "", "cost": "J/m", "value": "J"}[name.split("/")[0]]
        extra = f"; {colors.forbidden} cells forbidden (grey)" if colors.forbidden else ""
        self.gui_legend.content = f"`{name}` ({colors.cmap}): {colors.vmin:.3g} to {colors.vmax:.3g} {unit}{extra}"

    def _set_camera(self) -> None:
        g, h = self.map.grid, self.map.height
        (cx, cy), span = g.center, max(g.size)
        z = float(np.median(h))
        eye = (cx, cy - 0.5 * span, z + 0.6 * span)  # from the south (-y), looking down at ~50 degrees
        self.server.initial_camera.look_at = (cx, cy, z)
        self.server.initial_camera.position = eye
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        for client in self.server.get_clients().values():
            client.camera.look_at = (cx, cy, z)
            client.camera.position = eye

    def _ground_z(self, xy) -> float:
        r, c = self.map.grid.world_to_cell(np.asarray(xy))
        return float(self.map.height[int(r), int(c)])

    def _draw_endpoints(self) -> None:
        scene = self.server.scene
        span = max(self.map.grid.size)
        self._endpoints = {}
        for label, xy, color in (("start", self.start, (255, 255, 255)), ("goal", self.goal, (255, 40, 40))):
            handle = scene.add_transform_controls(
                f"/{label}", scale=0.06 * span, active_axes=(True, True, False), disable_rotations=True,
                position=(xy[0], xy[1], self._ground_z(xy) + 0.3),
            )
            scene.add_icosphere(f"/{label}/marker", radius=0.006 * span + 0.1, color=color)
            handle.on_update(lambda ev, label=label: self._guard(lambda: self._dragged(label, ev)))
            self._endpoints[label] = handle

    def _load_clicked(self) -> None:
        path = self.gui_map_path.value.strip()
        if not path:
            raise ValueError("type the path of a height-map file (.npz with height + resolution) into 'map file' first")
        self.set_map(load_map(path))
        self.message(f"loaded {path}")

    # ---------------------------------------------------------------- start / goal
    def _check_xy(self, xy, label: str) -> tuple[float, float] | None:
        if self.map is None:
            self.message("no map loaded", error=True)
            return None
        if not bool(self.map.grid.contains(np.asarray(xy, dtype=float))):
            g = self.map.grid
            self.message(f"{label} ({xy[0]:.2f}, {xy[1]:.2f}) is off the map: x in [{g.origin[0]:.1f}, {g.origin[0] + g.size[0]:.1f}], "
                         f"y in [{g.origin[1]:.1f}, {g.origin[1] + g.size[1]:.1f}] m", error=True)
            return None
        return float(xy[0]), float(xy[1])

    def set_endpoint(self, label: str, xy, replan: bool = True) -> bool:
        """Move the start or goal to world ``xy``; returns False (and says why in the page) if off the map."""
        ok = self._check_xy(xy, label)
        if self.map is None:
            return False
        old = getattr(self, label)
        if ok is not None:
            setattr(self, label, ok)
        xy = getattr(self, label)
        self._endpoints[label].position = (xy[0], xy[1], self._ground_z(xy) + 0.3)
        if ok is not None and xy != old and replan:
            self.replan()
        return ok is not None

    def _dragged(self, label: str, ev) -> None:
        if ev.phase == "end":
            self.set_endpoint(label, tuple(ev.target.position[:2]), replan=self.gui_live.value)

    def _clicked(self, origin, direction) -> None:
        if self.map is None:
            return
        hit = sc.ray_heightmap(origin, direction, self.map.height, self.map.grid)
        if hit is None:
            self.message("click missed the terrain: goal unchanged (click on the map to set the goal)", error=True)
            return
        self.set_endpoint("goal", hit[:2], replan=True)

    # ---------------------------------------------------------------- energy / planning
    def energy_from_sliders(self) -> EnergyModel:
        """The energy model the sliders describe (fly/drive set the modes of those names; morph cost sets
        every switch's energy by its power, keeping its duration)."""
        modes = []
        for md in self._base_energy.modes:
            moved = {"fly": self.gui_fly.value, "drive": self.gui_drive.value}.get(md.name)
            if moved is not None and moved != getattr(self, "_slider0", {}).get(md.name):
                md = dataclasses.replace(md, power_W=float(moved))
            modes.append(md)
        morph = float(self.gui_morph.value)
        switches = self._base_energy.switches if morph == getattr(self, "_slider0", {}).get("morph") else tuple(  # untouched: as is
            dataclasses.replace(s, power_W=morph / s.time_s if s.time_s > 0 else 0.0) for s in self._base_energy.switches
        )
        return self._base_energy.replace(modes=tuple(modes), switches=switches, clearance_m=float(self.gui_clear.value))

    def _energy_changed(self) -> None:
        self.energy = self.energy_from_sliders()
        if self.gui_live.value:
            self.replan()

    def replan(self) -> None:
        """Plan from start to goal with the current energy model and draw it. Concurrent requests (a slider
        being dragged) collapse: the newest settings are planned once the running plan returns."""
        if self.map is None:
            self.message("no map loaded: nothing to plan on", error=True)
            return
        self._pending = True
        while self._pending:  # re-check after release: a request may have come in just before it
            if not self._plan_lock.acquire(blocking=False):
                return  # the running plan picks it up
            try:
                while self._pending:
                    self._pending = False
                    self._plan_once()
            finally:
                self._plan_lock.release()

    def _plan_once(self) -> None:
        planner = self._planner or _default_planner()
        m, energy, start, goal = self.map, self.energy_from_sliders(), self.start, self.goal
        t0 = time.perf_counter()
        try:
            p = planner(m.height, m.grid, start, goal, energy=energy, traversability=self.traversability)
        except ValueError as err:  # the planner rejects start/goal in an obstacle, off-map, ...
            self._show_plan(None, None)
            self.message(f"no plan: {err}", error=True)
            return
        ms = (time.perf_counter() - t0) * 1e3
        self.energy = energy
        self.plan_count += 1
        if not bool(p.reachable):
            self._show_plan(None, ms)
            self.message(f"goal ({goal[0]:.2f}, {goal[1]:.2f}) is unreachable (in an obstacle, or walled off) with this energy model", error=True)
            return
        self._show_plan(p, ms)
        self.message(f"planned in {ms:.0f} ms: {float(p.energy_J):.0f} J, {float(p.time_s):.1f} s")

    def _show_plan(self, p, ms: float | None) -> None:
        scene = self.server.scene
        for node in self._path_nodes:
            node.remove()
        self._path_nodes = []
        self.plan, self.plan_ms = p, ms
        segs = list(p.segments) if p is not None else []
        self.path, connectors = sc.path_segments(segs)
        self.switches, kinds = sc.switch_markers(segs)
        thick = 0.004 * max(self.map.grid.size) + 0.03 if self.map is not None else 0.05
        for mode, seg in self.path.items():
            self._path_nodes.append(scene.add_line_segments(f"/path/{mode}", seg, sc.mode_color(mode), thickness=thick))
        if len(connectors):
            self._path_nodes.append(scene.add_line_segments("/path/morph", connectors, sc.SWITCH_RGB, thickness=thick))
        for i, (pt, (a, b)) in enumerate(zip(self.switches, kinds)):
            self._path_nodes.append(scene.add_icosphere(f"/path/switch_{i}", radius=2 * thick, color=sc.SWITCH_RGB, position=tuple(pt)))
            scene.add_label(f"/path/switch_{i}/label", f"{a}→{b}", position=(0.0, 0.0, 3 * thick))  # removed with its parent
        if p is None:
            self.gui_summary.content = "no plan" + (f" (planner took {ms:.0f} ms)" if ms is not None else "")
            return
        if self.map is not None:
            mode_names = self.energy.names
            try:
                extra = plan_layers(p, mode_names, self.map.grid)
            except ValueError as err:
                extra = {}
                self.message(f"plan layers not shown: {err}", error=True)
            self.layers = {k: v for k, v in self.layers.items() if not k.startswith(("cost/", "value/"))} | extra
            self._set_layer_options()
            if self.gui_layer.value.startswith(("cost/", "value/")):
                self._draw_terrain()
        legend = " · ".join(f"{m}: rgb{sc.mode_color(m)}" for m in self.path)
        took = f"planned in **{ms:.0f} ms**" if ms is not None else "loaded from file"
        nums = [f"{float(v):{fmt}} {unit}" for v, fmt, unit in ((p.energy_J, ".0f", "J"), (p.time_s, ".1f", "s"),
                                                                 (p.length_m, ".1f", "m")) if np.isfinite(float(v))]
        nums.append(f"{len(self.switches)} switch(es)")
        self.gui_summary.content = f"{took}  \n{' · '.join(nums)}  \n{legend}"

    # ---------------------------------------------------------------- lifecycle
    @property
    def url(self) -> str:
        """The page's address, ``http://host:port``."""
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def stop(self) -> None:
        """Stop the playback (if any) and the server."""
        if self.playback is not None:
            self.playback.stop()
        self.server.stop()

    def _repr_html_(self) -> str:
        """Inline in a notebook (the browser must reach the server, e.g. a local Jupyter)."""
        return (f'<iframe src="{self.url}" width="100%" height="600" style="border:0"></iframe>'
                f'<a href="{self.url}" target="_blank">open the m4jax viewer at {self.url}</a>')
