"""A TF tree from ``/tf`` and ``/tf_static``: frames, stamped transforms, and interpolated look-ups.

Each transform is ``parent -> child``: the pose of ``child`` in ``parent`` as an m4jax pose row
``(qw, qx, qy, qz, x, y, z)`` (:mod:`m4jax.interop.poses`). A static transform holds at every time; a dynamic
one is sampled at its stamps, which must not go back in time for one edge. :meth:`TFTree.lookup` chains the
edges between two frames and, per dynamic edge, interpolates between the two samples around the query time
(translation linearly, rotation by slerp); a query more than ``tolerance_s`` outside an edge's samples is an
error, as are unknown frames, frames in different trees, and a child given two parents.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product of ``(..., 4)`` wxyz quaternions."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, np.float64), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_rotate(q, v) -> np.ndarray:
    """Rotate ``(..., 3)`` vectors by ``(..., 4)`` unit wxyz quaternions."""
    q = np.asarray(q, np.float64)
    qv = np.concatenate([np.zeros(np.shape(v)[:-1] + (1,)), np.asarray(v, np.float64)], axis=-1)
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return quat_mul(quat_mul(q, qv), conj)[..., 1:]


def compose(a, b) -> np.ndarray:
    """``a @ b`` of two pose rows ``(qw, qx, qy, qz, x, y, z)``: the pose of b's child in a's parent."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return np.concatenate([quat_mul(a[:4], b[:4]), a[4:] + quat_rotate(a[:4], b[4:])])


def inverse(a) -> np.ndarray:
    """The inverse of a pose row."""
    a = np.asarray(a, np.float64)
    conj = a[:4] * np.array([1.0, -1.0, -1.0, -1.0])
    return np.concatenate([conj, -quat_rotate(conj, a[4:])])


def slerp(q0, q1, u: float) -> np.ndarray:
    """Spherical interpolation between unit wxyz quaternions at fraction ``u`` in [0, 1] (shortest arc)."""
    q0, q1 = np.asarray(q0, np.float64), np.asarray(q1, np.float64)
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly equal: normalised lerp is exact to float precision
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(min(dot, 1.0))
    return (np.sin((1 - u) * theta) * q0 + np.sin(u * theta) * q1) / np.sin(theta)


def interpolate(times, rows, t: float, tolerance_s: float, what: str) -> np.ndarray:
    """The pose row at ``t`` from samples ``rows (T, 7)`` at non-decreasing ``times (T,)``.

    Between samples: translation lerp, rotation slerp. Up to ``tolerance_s`` outside the samples: the end sample.
    Further out: a ValueError naming ``what`` and the covered span.
    """
    times = np.asarray(times, np.float64)
    if t < times[0] - tolerance_s or t > times[-1] + tolerance_s:
        raise ValueError(f"{what}: no transform at {t:.9f} s; samples cover [{times[0]:.9f}, {times[-1]:.9f}] s "
                         f"(tolerance {tolerance_s:g} s)")
    k = int(np.searchsorted(times, t, side="right"))
    if k == 0:
        return np.asarray(rows[0], np.float64)
    if k == len(times):
        return np.asarray(rows[-1], np.float64)
    t0, t1 = times[k - 1], times[k]
    u = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
    a, b = np.asarray(rows[k - 1], np.float64), np.asarray(rows[k], np.float64)
    return np.concatenate([slerp(a[:4], b[:4], u), a[4:] + u * (b[4:] - a[4:])])


@dataclasses.dataclass
class _Edge:
    parent: str
    static: bool
    times: list = dataclasses.field(default_factory=list)
    rows: list = dataclasses.field(default_factory=list)


class TFTree:
    """Transforms between named frames, filled from TF messages (or :meth:`add`), queried with :meth:`lookup`.

    Args:
        tolerance_s: how far outside a dynamic edge's samples a look-up may reach (it then takes the end sample).
    """

    def __init__(self, tolerance_s: float = 0.05):
        self.tolerance_s = float(tolerance_s)
        self._edges: dict[str, _Edge] = {}

    @property
    def frames(self) -> list[str]:
        """Every frame named so far, sorted."""
        return sorted(set(self._edges) | {e.parent for e in self._edges.values()})

    def add(self, parent: str, child: str, t_s: float, row, static: bool = False) -> None:
        """Record ``child``'s pose in ``parent`` at ``t_s`` (a static one holds at every time)."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if not parent or not child or parent == child:
            raise ValueError(f"a transform needs two different, named frames; got parent {parent!r}, child {child!r}")
        row = np.asarray(row, np.float64)
        if row.shape != (7,) or not np.isfinite(row).all() or np.linalg.norm(row[:4]) < 1e-6:
            raise ValueError(f"transform {parent} -> {child} at {t_s} s is not a finite pose with a non-zero quaternion")
        row = np.concatenate([row[:4] / np.linalg.norm(row[:4]), row[4:]])
        e = self._edges.get(child)
        if e is None:
            e = self._edges[child] = _Edge(parent, static)
        elif e.parent != parent:
            raise ValueError(f"frame {child!r} has two parents, {e.parent!r} and {parent!r}; a TF tree gives each "
                             "frame one parent")
        elif e.static != static:
            raise ValueError(f"transform {parent} -> {child} is published both on /tf and /tf_static")
        if static:
            e.times, e.rows = [0.0], [row]
            return
        if e.times and t_s < e.times[-1]:
            raise ValueError(f"transform {parent} -> {child}: stamps are not monotonic ({t_s:.9f} s after "
                             f"{e.times[-1]:.9f} s); the bag's TF samples of one edge must not go back in time")
        e.times.append(float(t_s))
        e.rows.append(row)

    def add_message(self, message, static: bool = False) -> int:
        """Add every transform of a ``tf2_msgs/TFMessage``; returns how many."""
        from m4jax.interop.ros_messages import stamp_s, transform_row

        for tr in message.transforms:
            self.add(tr.header.frame_id, tr.child_frame_id, stamp_s(tr.header), transform_row(tr.transform), static)
        return len(message.transforms)

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._edges:
            chain.append(self._edges[chain[-1]].parent)
            if len(chain) > len(self._edges) + 1:
                raise ValueError(f"the TF tree has a loop through {frame!r}")
        return chain

    def root(self, frame: str) -> str:
        """The root of ``frame``'s tree (the frame itself when it has no parent)."""
        return self._chain(frame.lstrip("/"))[-1]

    def _to_parent(self, child: str, t_s: float) -> np.ndarray:
        e = self._edges[child]
        if e.static:
            return e.rows[0]
        return interpolate(e.times, e.rows, t_s, self.tolerance_s, f"transform {e.parent} -> {child}")

    def lookup(self, target: str, source: str, t_s: float) -> np.ndarray:
        """The pose row of frame ``source`` in frame ``target`` at ``t_s`` (maps source points into target)."""
        target, source = target.lstrip("/"), source.lstrip("/")
        known = self.frames
        for f, what in ((target, "target"), (source, "source")):
            if f not in known:
                raise ValueError(f"TF has no frame {f!r} ({what}); its frames are {', '.join(known) or 'none'}")
        up_s, up_t = self._chain(source), self._chain(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            raise ValueError(f"frames {source!r} and {target!r} are in different TF trees (roots {up_s[-1]!r} and "
                             f"{up_t[-1]!r}); no transform connects them")
        ident = np.array([1.0, 0, 0, 0, 0, 0, 0])
        src_in_common = ident
        for f in up_s[: up_s.index(common)]:
            src_in_common = compose(self._to_parent(f, t_s), src_in_common)
        tgt_in_common = ident
        for f in up_t[: up_t.index(common)]:
            tgt_in_common = compose(self._to_parent(f, t_s), tgt_in_common)
        return compose(inverse(tgt_in_common), src_in_common)
